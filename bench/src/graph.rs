//! `flotilla-bench graph`: the main job's timing (the paper's 12-process graph at 1 kHz,
//! driven through the real `flotilla launch`) against cyclictest with as many threads, run
//! back to back and interleaved: ours, cyclictest, ours, cyclictest.
//!
//! Release jitter of every task (wake - release, from each task's hdrhistogram in
//! `<out>/tasks/<name>.json`) is put into the same whole-microsecond buckets as cyclictest's
//! `-h` histogram (truncated), and both tools' percentiles are read off those buckets the
//! same way, so the ratios compare like with like. The runtime's own cost per cycle
//! (`overhead_ns`), the sensor-to-actuator latency with its parts, and the deadline-miss rate
//! come from the same runs.

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use clap::Args;
use flotilla::config::Config;
use flotilla::exec::graph as fgraph;
use flotilla_runtime::{LatencyRecorder, Percentiles, TaskMetrics};
use serde_json::{json, Value};

use crate::conditions::Machine;
use crate::cyclictest;
use crate::floor::{self, Floor};
use crate::graphrun::{self, hdr_to_us_buckets, pct_us_json, us1, Activity, LaunchSpec, Watcher};
use crate::stats::{bucket_ratio, show_bucket, show_ratio, BucketValue, UsBuckets};

/// Options of `flotilla-bench graph`.
#[derive(Debug, Clone, Args)]
pub struct GraphArgs {
    /// Seconds of each run (the graph's --duration, cyclictest's -D).
    #[arg(long, default_value_t = 20)]
    pub duration: u64,
    /// Rounds of (ours, cyclictest).
    #[arg(long, default_value_t = 2)]
    pub rounds: u64,
    /// cyclictest's histogram length in us (-h); also the length of our buckets.
    #[arg(long, default_value_t = 20_000)]
    pub hist_us: usize,
    /// Do not run cyclictest (only our figures are printed).
    #[arg(long)]
    pub no_cyclictest: bool,
    /// Do not try `apt-get install -y rt-tests` when cyclictest is missing.
    #[arg(long)]
    pub no_install: bool,
    /// Keep the run folders (printed) instead of removing them.
    #[arg(long)]
    pub keep: bool,
    /// Instead: N alternated pairs of launches without and with the live view
    /// (`--live`) and one connected client subscribed to every channel; prints the median
    /// ratio (with / without) of the tasks' jitter p99 and its spread (bench/src/live.rs).
    #[arg(long, value_name = "N")]
    pub live_pairs: Option<u64>,
    /// Do not run the process floor (one absolute `clock_nanosleep` process per task, at
    /// its cpu and priority, after each round's cyclictest).
    #[arg(long)]
    pub no_floor: bool,
}

struct OursRun {
    round: u64,
    run: graphrun::LaunchRun,
    pooled: UsBuckets,
    activity: Activity,
    pm_qos: String,
}

struct CtRun {
    round: u64,
    /// cyclictest's CPU time (user + system), s.
    cpu_s: f64,
    command: String,
    pooled: UsBuckets,
    dma_latency: Option<String>,
    stderr: String,
    activity: Activity,
}

struct Fig {
    n: u64,
    p50: Option<BucketValue>,
    p99: Option<BucketValue>,
    p999: Option<BucketValue>,
    max_us: u64,
    late: u64,
    late_share: f64,
}

fn fig(b: &UsBuckets, period_us: u64) -> Fig {
    Fig {
        n: b.total(),
        p50: b.quantile(0.5),
        p99: b.quantile(0.99),
        p999: b.quantile(0.999),
        max_us: b.max_us,
        late: b.count_at_or_above(period_us),
        late_share: b.share_at_or_above(period_us),
    }
}

fn fig_json(f: &Fig) -> Value {
    json!({
        "samples": f.n, "p50_us": f.p50, "p99_us": f.p99, "p999_us": f.p999, "max_us": f.max_us,
        "later_than_period": f.late, "later_than_period_share": f.late_share,
    })
}

fn row(label: &str, secs: u64, f: &Fig, misses: Option<(u64, u64)>) {
    let (m, mp) = match misses {
        Some((m, c)) if c > 0 => (m.to_string(), format!("{:.4}", m as f64 * 100.0 / c as f64)),
        _ => ("-".into(), "-".into()),
    };
    println!(
        "{:<26} {:>4} {:>9} {:>6} {:>6} {:>7} {:>7} {:>8} {:>9.4} {:>7} {:>8}",
        label,
        secs,
        f.n,
        show_bucket(f.p50),
        show_bucket(f.p99),
        show_bucket(f.p999),
        f.max_us,
        f.late,
        f.late_share * 100.0,
        m,
        mp
    );
}

fn pct(h: &hdrhistogram::Histogram<u64>) -> Percentiles {
    Percentiles::from_histogram(h)
}

/// The percentiles, or None when nothing was recorded (nothing to print).
fn some(p: Percentiles) -> Option<Percentiles> {
    (p.count > 0).then_some(p)
}

/// Runs `flotilla-bench graph`; prints the tables and returns the JSON document.
pub fn run(a: &GraphArgs) -> Result<Value> {
    if let Some(n) = a.live_pairs {
        return crate::live::run(a, n);
    }
    if a.duration == 0 || a.rounds == 0 {
        bail!("--duration and --rounds must be positive");
    }
    let machine = Machine::read();
    let exe = graphrun::flotilla_exe()?;
    let work = graphrun::WorkDir::new("graph", a.keep)?;
    let mut cfg = Config::paper();
    cfg.duration = a.duration as f64;
    let cfg_path = work.path.join("paper.toml");
    graphrun::write_config(&cfg, &cfg_path)?;
    let instances = fgraph::instances(&cfg, flotilla::launch::Mode::Realtime);
    let threads = instances.len();
    let period_us = (cfg.step * 1e6).round() as u64;
    if a.hist_us as u64 <= period_us {
        bail!("--hist-us must exceed the period ({period_us} us)");
    }
    let prio = instances
        .iter()
        .filter_map(|t| t.rt.priority)
        .max()
        .unwrap_or(80);
    let (ct, notes) = if a.no_cyclictest {
        (
            Err("cyclictest skipped (--no-cyclictest)".to_string()),
            Vec::new(),
        )
    } else {
        cyclictest::ensure(!a.no_install)
    };
    let ct_version = ct.as_ref().ok().map(|p| cyclictest::version(p));

    println!("flotilla-bench graph: the paper's process graph through `flotilla launch` against cyclictest, interleaved (ours, cyclictest, ...)");
    machine.print();
    println!("# flotilla    {}", exe.display());
    for n in &notes {
        println!("# cyclictest  {n}");
    }
    match (&ct, &ct_version) {
        (Ok(p), Some(v)) => println!("# cyclictest  {} ({v})", p.display()),
        (Err(why), _) => println!("# cyclictest  NOT RUN: {why}; only our figures are printed"),
        _ => {}
    }
    println!(
        "# settings    configs/paper.toml (built in): {} vessels, {threads} processes, period {period_us} us, SCHED_FIFO {}..{}; {} round(s) of {} s per tool; histogram {} us",
        cfg.vessels.len(),
        instances.iter().filter_map(|t| t.rt.priority).min().unwrap_or(0),
        prio,
        a.rounds,
        a.duration,
        a.hist_us
    );
    let pins: Vec<String> = ["plant", "sensor", "observer", "controller"]
        .iter()
        .zip([
            &cfg.graph.tasks.plant,
            &cfg.graph.tasks.sensor,
            &cfg.graph.tasks.observer,
            &cfg.graph.tasks.controller,
        ])
        .map(|(k, t)| format!("{k} cpu {} prio {}", t.cpu, t.priority))
        .collect();
    println!(
        "# compare     graph tasks pinned as configured ({}); cyclictest: {threads} threads, unpinned (no -a), all SCHED_FIFO {prio}, mlockall (-m)",
        pins.join(", ")
    );
    let _ = std::io::stdout().flush();

    let watcher = Watcher::start();
    let mut ours: Vec<OursRun> = Vec::new();
    let mut cts: Vec<CtRun> = Vec::new();
    let mut floors: Vec<Floor> = Vec::new();
    for round in 1..=a.rounds {
        let out = work.path.join(format!("run-{round}"));
        let t0 = Instant::now();
        let run = graphrun::launch(&LaunchSpec {
            config: &cfg_path,
            duration: cfg.duration,
            out: &out,
            lockstep: false,
            timeout: Duration::from_secs(a.duration + 60),
            window: Some(graphrun::middle_window(threads, cfg.duration)),
            live: None,
            memory: false,
        })?;
        watcher.sample();
        let activity = watcher.between(t0, Instant::now());
        let pm_qos = if run.report.machine.cpu_dma_latency_granted {
            "/dev/cpu_dma_latency held at 0 us by the launcher (report.json machine.cpu_dma_latency_granted)"
        } else {
            "the launcher's /dev/cpu_dma_latency request was REFUSED (machine.cpu_dma_latency_granted false)"
        }
        .to_owned();
        let pooled = hdr_to_us_buckets(&run.pooled()?.jitter, a.hist_us);
        println!("# ours {round}      {}", run.describe_conditions());
        println!(
            "# ours {round}      exit {:?}, wall {:.1} s, cpu steady {}; iceoryx2 files left: {}; foreign real-time processes: {}",
            run.exit_code,
            run.wall_s,
            run.steady.describe(&run.report),
            if run.leftovers.is_empty() { "none".to_owned() } else { run.leftovers.join(" ") },
            activity.describe()
        );
        for w in &run.report.machine.warnings {
            println!("# WARNING     {w}");
        }
        if a.keep {
            println!("# kept        {}", out.display());
        } else {
            let _ = std::fs::remove_dir_all(&out);
        }
        // The floor mirrors the tasks that ran the real-time loop: their cpu and priority.
        let placement: Vec<(Option<usize>, Option<i32>)> = run
            .report
            .tasks
            .iter()
            .filter_map(|t| t.run.as_ref())
            .filter(|x| x.loop_cpu_ns.is_some())
            .map(|x| (x.cpu, x.priority))
            .collect();
        ours.push(OursRun {
            round,
            run,
            pooled,
            activity,
            pm_qos,
        });
        if let Ok(path) = &ct {
            let args: Vec<String> = [
                "-m",
                "-p",
                &prio.to_string(),
                "-i",
                &period_us.to_string(),
                "-d",
                "0",
                "-t",
                &threads.to_string(),
                "-D",
                &a.duration.to_string(),
                "-q",
                "-h",
                &a.hist_us.to_string(),
            ]
            .iter()
            .map(|s| s.to_string())
            .collect();
            let t0 = Instant::now();
            let cpu0 = graphrun::children_cpu_s();
            let o = cyclictest::run(
                path,
                &args,
                Duration::from_secs(a.duration),
                a.hist_us,
                threads,
            )?;
            let cpu_s = graphrun::children_cpu_s() - cpu0;
            watcher.sample();
            let activity = watcher.between(t0, Instant::now());
            let mut pooled = UsBuckets::new(a.hist_us);
            for t in &o.parsed.threads {
                pooled.merge(t);
            }
            println!(
                "# cyclictest {round} {}; {}; foreign real-time processes: {}",
                o.command,
                o.parsed
                    .dma_latency
                    .clone()
                    .unwrap_or_else(|| "no /dev/cpu_dma_latency line".into()),
                activity.describe()
            );
            cts.push(CtRun {
                round,
                cpu_s,
                command: o.command,
                pooled,
                dma_latency: o.parsed.dma_latency,
                stderr: o.stderr.trim().to_owned(),
                activity,
            });
        }
        if !a.no_floor && !placement.is_empty() {
            match floor::run(
                &placement,
                period_us * 1000,
                Duration::from_secs(a.duration),
                cfg.graph.cpu_sample_every.max(1),
                None,
            ) {
                Ok(f) => {
                    println!(
                        "# floor {round}     {} processes, absolute clock_nanosleep at {period_us} us, each at its task's cpu and priority: {} us CPU per wake-up{}",
                        f.processes,
                        f.cpu_us_per_cycle().map_or("-".into(), |v| format!("{v:.2}")),
                        if f.rt_granted { "" } else { " (SCHED_FIFO or affinity NOT granted)" }
                    );
                    floors.push(f);
                }
                Err(e) => println!("# floor {round}     NOT RUN: {e:#}"),
            }
        }
        let _ = std::io::stdout().flush();
    }
    drop(watcher);
    for e in cts
        .iter()
        .map(|c| c.stderr.as_str())
        .filter(|s| !s.is_empty())
        .collect::<std::collections::BTreeSet<_>>()
    {
        println!("# cyclictest stderr: {}", e.replace('\n', " | "));
    }
    println!("# PM QoS      ours: {}", ours[0].pm_qos);
    let conditions_ok = ours.iter().all(|o| o.run.rt_granted());
    if !conditions_ok {
        println!("# WARNING     real-time treatment NOT granted in every run: the figures are not those of a real-time graph");
    }

    // Table 1: pooled jitter per run and over all runs.
    println!();
    println!(
        "{:<26} {:>4} {:>9} {:>6} {:>6} {:>7} {:>7} {:>8} {:>9} {:>7} {:>8}",
        "jitter (us), all threads",
        "s",
        "wake-ups",
        "p50",
        "p99",
        "p99.9",
        "max",
        "> period",
        "> period %",
        "misses",
        "miss %"
    );
    let misses = |r: &graphrun::LaunchRun| (r.report.deadline_misses_total, r.report.cycles_total);
    let mut runs_json = Vec::new();
    let mut ct_json = Vec::new();
    for r in 1..=a.rounds {
        if let Some(o) = ours.iter().find(|o| o.round == r) {
            let f = fig(&o.pooled, period_us);
            row(
                &format!("graph run {r}"),
                a.duration,
                &f,
                Some(misses(&o.run)),
            );
            let mut j = o.run.summary_json();
            j["pooled_jitter"] = fig_json(&f);
            j["foreign_activity"] = json!(o.activity);
            j["pm_qos"] = json!(o.pm_qos);
            runs_json.push(j);
        }
        if let Some(c) = cts.iter().find(|c| c.round == r) {
            let f = fig(&c.pooled, period_us);
            row(&format!("cyclictest run {r}"), a.duration, &f, None);
            ct_json.push(json!({
                "round": r, "command": c.command, "pooled_jitter": fig_json(&f),
                "dma_latency": c.dma_latency, "stderr": c.stderr, "foreign_activity": c.activity,
                "cpu_s": c.cpu_s,
            }));
        }
    }
    let mut ours_all = UsBuckets::new(a.hist_us);
    let (mut m_all, mut c_all) = (0u64, 0u64);
    for o in &ours {
        ours_all.merge(&o.pooled);
        let (m, c) = misses(&o.run);
        m_all += m;
        c_all += c;
    }
    let all = if a.rounds == 1 {
        "1 run".to_owned()
    } else {
        format!("all {} runs", a.rounds)
    };
    let fo = fig(&ours_all, period_us);
    let secs = a.duration * a.rounds;
    row(&format!("graph, {all}"), secs, &fo, Some((m_all, c_all)));
    let ct_all = (!cts.is_empty()).then(|| {
        let mut b = UsBuckets::new(a.hist_us);
        for c in &cts {
            b.merge(&c.pooled);
        }
        b
    });
    let fc = ct_all.as_ref().map(|b| fig(b, period_us));
    let (r50, r99) = match &fc {
        Some(fc) => {
            row(&format!("cyclictest, {all}"), secs, fc, None);
            let r50 = bucket_ratio(fo.p50, fc.p50);
            let r99 = bucket_ratio(fo.p99, fc.p99);
            println!(
                "{:<26} {:>4} {:>9} {:>6} {:>6} {:>7} {:>7}",
                "graph / cyclictest",
                "",
                "",
                show_ratio(r50),
                show_ratio(r99),
                show_ratio(bucket_ratio(fo.p999, fc.p999)),
                show_ratio(crate::stats::ratio(fo.max_us as f64, fc.max_us as f64))
            );
            (r50, r99)
        }
        None => (None, None),
    };

    // Table 2: per task, all runs merged.
    let names: Vec<String> = ours[0].run.tasks.iter().map(|t| t.name.clone()).collect();
    let info = |name: &str| {
        let t = ours[0].run.report.task(name).and_then(|t| t.run.as_ref());
        (
            t.and_then(|t| t.cpu),
            t.and_then(|t| t.priority),
            t.map(|t| t.phase_ns),
        )
    };
    println!();
    println!(
        "{:<13} {:>3} {:>4} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>9} {:>9} {:>7}",
        "task",
        "cpu",
        "prio",
        "phase",
        "cycles",
        "jit p50",
        "p99",
        "p99.9",
        "max",
        "p50/ct",
        "p99/ct",
        "ovh p50",
        "ovh p99",
        "misses"
    );
    let mut tasks_json = Vec::new();
    let mut worst_ovh: Option<(String, u64)> = None;
    let mut merged_by_name: Vec<(String, TaskMetrics)> = Vec::new();
    for name in &names {
        let mut m = TaskMetrics::new();
        let mut ovh: Option<LatencyRecorder> = None;
        for o in &ours {
            if let Some(t) = o.run.tasks.iter().find(|t| t.name == *name) {
                m.merge(&t.metrics)?;
                if let Some(x) = &t.overhead {
                    match &mut ovh {
                        Some(acc) => acc.merge(x)?,
                        None => ovh = Some(x.clone()),
                    }
                }
            }
        }
        let j = some(pct(&m.jitter));
        let b = hdr_to_us_buckets(&m.jitter, a.hist_us);
        let (t50, t99) = match &fc {
            Some(fc) => (
                bucket_ratio(b.quantile(0.5), fc.p50),
                bucket_ratio(b.quantile(0.99), fc.p99),
            ),
            None => (None, None),
        };
        let op = ovh.as_ref().and_then(|o| some(o.percentiles()));
        if let Some(p) = op {
            if worst_ovh.as_ref().is_none_or(|w| p.p99 > w.1) {
                worst_ovh = Some((name.clone(), p.p99));
            }
        }
        let (cpu, priority, phase_ns) = info(name);
        println!(
            "{:<13} {:>3} {:>4} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7} {:>9} {:>9} {:>7}",
            name,
            cpu.map_or("-".into(), |c| c.to_string()),
            priority.map_or("-".into(), |c| c.to_string()),
            us1(phase_ns).trim_end_matches(".0"),
            m.cycles,
            us1(j.map(|p| p.p50)),
            us1(j.map(|p| p.p99)),
            us1(j.map(|p| p.p999)),
            us1(j.map(|p| p.max)),
            show_ratio(t50),
            show_ratio(t99),
            us1(op.map(|p| p.p50)),
            us1(op.map(|p| p.p99)),
            m.deadline_misses
        );
        tasks_json.push(json!({
            "name": name, "cpu": cpu, "priority": priority, "phase_ns": phase_ns,
            "cycles": m.cycles, "deadline_misses": m.deadline_misses, "skipped": m.skipped,
            "stale_inputs": m.stale_inputs,
            "jitter_us": j.as_ref().map(pct_us_json),
            "exec_us": some(pct(&m.exec)).as_ref().map(pct_us_json),
            "response_us": some(pct(&m.response)).as_ref().map(pct_us_json),
            "overhead_us": op.as_ref().map(pct_us_json),
            "ratio_to_cyclictest": {"p50": t50, "p99": t99},
        }));
        merged_by_name.push((name.clone(), m));
    }
    println!("(jitter = wake - release in us from each task's hdrhistogram, all runs merged; p50/ct and p99/ct: the task's whole-us bucket percentile over cyclictest's all-thread one; ovh = the runtime's own cost per cycle, execution minus the task's step; misses = response > deadline)");

    // Latency and its parts.
    let mut lat: Option<LatencyRecorder> = None;
    let mut pick: Option<LatencyRecorder> = None;
    for o in &ours {
        for (acc, x) in [(&mut lat, &o.run.latency), (&mut pick, &o.run.pickup)] {
            if let Some(x) = x {
                match acc {
                    Some(a) => a.merge(x)?,
                    None => *acc = Some(x.clone()),
                }
            }
        }
    }
    let plant_phase = info("plant").2.unwrap_or(0);
    let offsets: Vec<u64> = names
        .iter()
        .filter(|n| n.starts_with("controller."))
        .filter_map(|n| info(n).2)
        .map(|p| p.saturating_sub(plant_phase))
        .collect();
    let mut ctl = TaskMetrics::new();
    for (n, m) in &merged_by_name {
        if n.starts_with("controller.") {
            ctl.merge(m)?;
        }
    }
    let plant_m = merged_by_name
        .iter()
        .find(|(n, _)| n == "plant")
        .and_then(|(_, m)| some(pct(&m.jitter)));
    let resp = some(pct(&ctl.response));
    let lp = lat.as_ref().and_then(|l| some(l.percentiles()));
    let pp = pick.as_ref().and_then(|l| some(l.percentiles()));
    let off_mean = if offsets.is_empty() {
        None
    } else {
        Some(offsets.iter().sum::<u64>() / offsets.len() as u64)
    };
    println!();
    println!(
        "{:<62} {:>8} {:>8} {:>8} {:>8}",
        "sensor-to-actuator latency (us), all runs", "p50", "p99", "p99.9", "max"
    );
    let prow = |label: &str, p: Option<Percentiles>| {
        println!(
            "{:<62} {:>8} {:>8} {:>8} {:>8}",
            label,
            us1(p.map(|p| p.p50)),
            us1(p.map(|p| p.p99)),
            us1(p.map(|p| p.p999)),
            us1(p.map(|p| p.max))
        );
    };
    prow(
        "latency: plant's sample -> controller publishes the command",
        lp,
    );
    println!(
        "{:<62} {:>8}   (configured; {} .. {} over the controllers)",
        "  = phase of the controller after the plant (mean)",
        us1(off_mean),
        us1(offsets.iter().min().copied()),
        us1(offsets.iter().max().copied())
    );
    prow(
        "  + controller response (release -> done), all controllers",
        resp,
    );
    // The plant samples the fleet at its release instant (`Sea::begin`), so its own
    // wake-up jitter is not in the latency; it is in the pickup below.
    let predicted = off_mean.zip(resp).map(|(o, r)| o + r.p50);
    println!(
        "{:<62} {:>8}   (percentiles do not add; a check at p50 only)",
        "  phase + response p50",
        us1(predicted)
    );
    prow(
        "pickup: command published -> plant's next wake (applied)",
        pp,
    );
    let round_trip = lp.zip(pp).map(|(l, p)| l.p50 + p.p50);
    println!(
        "{:<62} {:>8}   (one period = {period_us} us, + the plant's wake-up jitter)",
        "latency p50 + pickup p50",
        us1(round_trip)
    );

    // Misses and goals.
    let miss_rate = if c_all > 0 {
        m_all as f64 / c_all as f64
    } else {
        0.0
    };
    println!();
    println!(
        "deadline misses: graph {m_all} of {c_all} task cycles ({:.4} %, response > deadline); jitter >= one period: graph {:.4} %, cyclictest {}",
        miss_rate * 100.0,
        fo.late_share * 100.0,
        fc.as_ref().map_or("-".into(), |f| format!("{:.4} % of wake-ups ({} of {})", f.late_share * 100.0, f.late, f.n))
    );
    let graph_cpu: f64 = ours.iter().map(|o| o.run.cpu.tasks_s()).sum();
    let ct_cpu: f64 = cts.iter().map(|c| c.cpu_s).sum();
    let per = |cpu: f64, n: u64| (n > 0).then(|| cpu * 1e6 / n as f64);
    let graph_per = per(graph_cpu, c_all);
    let ct_per = fc.as_ref().and_then(|f| per(ct_cpu, f.n));
    println!(
        "cpu (user + system): graph tasks {graph_cpu:.2} s = {} us per task cycle (start-up and teardown included); cyclictest {} = {} us per wake-up",
        graph_per.map_or("-".into(), |v| format!("{v:.1}")),
        if cts.is_empty() { "-".to_owned() } else { format!("{ct_cpu:.2} s") },
        ct_per.map_or("-".into(), |v| format!("{v:.1}"))
    );
    let cpu = cpu_figures(&ours, &floors, ct_per)?;
    let met = |r: Option<f64>| match r {
        Some(x) if x <= 1.2 => "met",
        Some(_) => "NOT met",
        None => "not decidable",
    };
    let caveat = if conditions_ok {
        ""
    } else {
        " (real-time treatment not granted)"
    };
    println!(
        "goal: graph jitter within 1.2x cyclictest (all threads): p50 {} ({}), p99 {} ({}){caveat}",
        show_ratio(r50),
        met(r50),
        show_ratio(r99),
        met(r99)
    );
    let ovh_met = worst_ovh.as_ref().map(|w| w.1 < 5_000);
    println!(
        "goal: runtime overhead p99 < 5 us in every task: worst {} = {} us ({}){caveat}",
        worst_ovh.as_ref().map_or("-", |w| w.0.as_str()),
        us1(worst_ovh.as_ref().map(|w| w.1)),
        match ovh_met {
            Some(true) => "met",
            Some(false) => "NOT met",
            None => "not decidable",
        }
    );
    println!("(whole-us buckets, cyclictest's truncation, for both tools; '> period' = wake-ups at least one period late)");

    let mut result = json!({
        "bench": "graph",
        "machine": machine,
        "flotilla": exe,
        "settings": {
            "config": "configs/paper.toml (built in)", "vessels": cfg.vessels.len(), "processes": threads,
            "period_us": period_us, "duration_s": a.duration, "rounds": a.rounds, "hist_us": a.hist_us,
            "cyclictest_priority": prio,
        },
        "conditions": {
            "all_rt_granted": conditions_ok,
            "cyclictest": match &ct { Ok(p) => json!({"path": p, "version": ct_version}), Err(e) => json!({"not_run": e}) },
        },
        "runs": runs_json,
        "cyclictest_runs": ct_json,
        "graph": {"pooled_jitter": fig_json(&fo), "deadline_misses": m_all, "cycles": c_all, "miss_rate": miss_rate, "cpu_s": graph_cpu, "cpu_us_per_cycle": graph_per},
        "cyclictest_cpu": {"cpu_s": ct_cpu, "cpu_us_per_wakeup": ct_per},
        "loop_cpu": cpu,
        "cyclictest": fc.as_ref().map(fig_json),
        "ratio_graph_over_cyclictest": {"p50": r50, "p99": r99},
        "tasks": tasks_json,
        "latency": {
            "latency_us": lp.as_ref().map(pct_us_json),
            "controller_phase_after_plant_us_mean": off_mean.map(|v| v as f64 / 1e3),
            "controller_response_us": resp.as_ref().map(pct_us_json),
            "plant_jitter_us": plant_m.as_ref().map(pct_us_json),
            "predicted_p50_us": predicted.map(|v| v as f64 / 1e3),
            "pickup_us": pp.as_ref().map(pct_us_json),
        },
        "goals": {
            "jitter_p50_within_1_2x": r50.map(|x| x <= 1.2),
            "jitter_p99_within_1_2x": r99.map(|x| x <= 1.2),
            "overhead_p99_below_5us": ovh_met,
            "worst_overhead_task": worst_ovh.as_ref().map(|w| w.0.clone()),
            "worst_overhead_p99_us": worst_ovh.as_ref().map(|w| w.1 as f64 / 1e3),
        },
    });
    result["work_dir"] = json!(work.path);
    result["kept"] = json!(a.keep);
    Ok(result)
}

/// A task's sampled figures over the rounds: p50 the rounds' mean, p99 the worst round's.
fn sampled(
    rows: &[&flotilla::report::TaskRun],
    f: fn(&flotilla::report::TaskRun) -> Option<flotilla::report::Pct>,
) -> Option<(f64, f64)> {
    let v: Vec<flotilla::report::Pct> = rows.iter().filter_map(|r| f(r)).collect();
    (!v.is_empty()).then(|| {
        (
            v.iter().map(|p| p.p50 as f64).sum::<f64>() / v.len() as f64 / 1e3,
            v.iter().map(|p| p.p99).max().unwrap_or(0) as f64 / 1e3,
        )
    })
}

/// CPU inside the loops (each task thread's scheduler count, start-up excluded) against the
/// process floor and cyclictest, and the sampled cycles per task; printed, and returned as
/// the JSON of the result's `loop_cpu`.
fn cpu_figures(ours: &[OursRun], floors: &[Floor], ct_per: Option<f64>) -> Result<Value> {
    let rows: Vec<&flotilla::report::TaskReport> = ours
        .iter()
        .flat_map(|o| o.run.report.tasks.iter())
        .collect();
    let (mut loop_cpu, mut loop_cycles) = (0u64, 0u64);
    for x in rows.iter().filter_map(|t| t.run.as_ref()) {
        if let Some(c) = x.loop_cpu_ns {
            loop_cpu += c;
            loop_cycles += x.cycles;
        }
    }
    let graph = (loop_cycles > 0).then(|| loop_cpu as f64 / 1e3 / loop_cycles as f64);
    let (fc, fn_) = floors
        .iter()
        .fold((0u64, 0u64), |(c, n), f| (c + f.loop_cpu_ns, n + f.cycles));
    let floor = (fn_ > 0).then(|| fc as f64 / 1e3 / fn_ as f64);
    let mut fh = LatencyRecorder::new();
    for f in floors {
        fh.merge(&f.cpu_cycle)?;
    }
    let fp = some(fh.percentiles());
    let ratio = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) if b > 0.0 => Some(a / b),
        _ => None,
    };
    let r_floor = ratio(graph, floor);
    let r_ct = ratio(graph, ct_per);
    let show = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
    let verdict = |r: Option<f64>| match r {
        Some(x) if x <= 1.5 => "met",
        Some(_) => "NOT met",
        None => "not decidable",
    };
    println!();
    println!(
        "{:<13} {:>10} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "task", "cpu/cycle", "cyc p50", "cyc p99", "ovh p50", "ovh p99", "preempted"
    );
    let names: Vec<String> = ours[0].run.tasks.iter().map(|t| t.name.clone()).collect();
    let mut tasks = Vec::new();
    let mut worst: Option<(String, f64)> = None;
    for name in &names {
        let runs: Vec<&flotilla::report::TaskRun> = rows
            .iter()
            .filter(|t| t.name == *name)
            .filter_map(|t| t.run.as_ref())
            .filter(|x| x.loop_cpu_ns.is_some())
            .collect();
        if runs.is_empty() {
            continue;
        }
        let lc: u64 = runs.iter().filter_map(|x| x.loop_cpu_ns).sum();
        let cy: u64 = runs.iter().map(|x| x.cycles).sum();
        let per = (cy > 0).then(|| lc as f64 / 1e3 / cy as f64);
        let cc = sampled(&runs, |x| x.cpu_cycle_ns);
        let co = sampled(&runs, |x| x.cpu_overhead_ns);
        let samples: u64 = runs.iter().map(|x| x.cpu_samples).sum();
        let pre: u64 = runs.iter().map(|x| x.cpu_preempted).sum();
        if let Some((_, p99)) = co {
            if worst.as_ref().is_none_or(|w| p99 > w.1) {
                worst = Some((name.clone(), p99));
            }
        }
        println!(
            "{:<13} {:>10} {:>9} {:>9} {:>9} {:>9} {:>10}",
            name,
            show(per),
            show(cc.map(|c| c.0)),
            show(cc.map(|c| c.1)),
            show(co.map(|c| c.0)),
            show(co.map(|c| c.1)),
            format!("{pre}/{samples}")
        );
        tasks.push(json!({
            "name": name, "cpu_us_per_cycle": per,
            "cpu_cycle_us": cc.map(|c| json!({"p50": c.0, "p99": c.1})),
            "cpu_overhead_us": co.map(|c| json!({"p50": c.0, "p99": c.1})),
            "samples": samples, "preempted": pre,
        }));
    }
    println!(
        "(us of CPU from each thread's /proc/thread-self/schedstat: cpu/cycle = the loop's CPU over its cycles, start-up excluded; cyc = a sampled cycle (one in 16) from before its wait to its end, the kernel's sleep and wake-up included; ovh = cyc minus the step, cycles that ran in one piece; p50 the rounds' mean, p99 the worst round's)"
    );
    println!(
        "process floor (one clock_nanosleep process per task, same cpu and priority, same reads): {} us CPU per wake-up; sampled cycle p50 {} p99 {} us",
        show(floor),
        show(fp.map(|p| p.p50 as f64 / 1e3)),
        show(fp.map(|p| p.p99 as f64 / 1e3))
    );
    println!(
        "goal: CPU per task cycle at most 1.5x the floor: graph {} us / process floor {} = {} ({}); / cyclictest's per wake-up {} = {} ({})",
        show(graph),
        show(floor),
        show(r_floor),
        verdict(r_floor),
        show(ct_per),
        show(r_ct),
        verdict(r_ct)
    );
    let above = match (&worst, fp) {
        (Some(w), Some(p)) => Some(w.1 - p.p99 as f64 / 1e3),
        _ => None,
    };
    println!(
        "goal: runtime overhead p99 < 5 us of CPU in every task: worst {} = {} us ({}); {} us above the floor's sampled p99 (its sleep, wake-up and counter read)",
        worst.as_ref().map_or("-", |w| w.0.as_str()),
        show(worst.as_ref().map(|w| w.1)),
        match &worst {
            Some(w) if w.1 < 5.0 => "met",
            Some(_) => "NOT met",
            None => "not decidable",
        },
        show(above)
    );
    Ok(json!({
        "graph_us_per_cycle": graph,
        "floor_us_per_wakeup": floor,
        "floor_processes": floors.first().map(|f| f.processes),
        "floor_rt_granted": floors.iter().all(|f| f.rt_granted),
        "floor_cycle_us": fp.map(|p| json!({"p50": p.p50 as f64 / 1e3, "p99": p.p99 as f64 / 1e3})),
        "ratio_graph_over_floor": r_floor,
        "ratio_graph_over_cyclictest": r_ct,
        "worst_cpu_overhead_task": worst.as_ref().map(|w| w.0.clone()),
        "worst_cpu_overhead_p99_us": worst.as_ref().map(|w| w.1),
        "worst_cpu_overhead_above_floor_p99_us": above,
        "tasks": tasks,
    }))
}
