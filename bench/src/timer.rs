//! `flotilla-bench timer`: the runtime's `CycleTimer` against cyclictest in the same run.
//!
//! Both tools get the same SCHED_FIFO priority, period, thread count and total duration, and
//! run in alternating halves (ours, cyclictest, ours, cyclictest). Both measure release
//! jitter = wake - release of an absolute `clock_nanosleep`. cyclictest's `-h` histogram has
//! whole-microsecond buckets (it truncates); ours is recorded into the runtime's
//! hdrhistogram (ns) *and* into the same whole-microsecond buckets, and the table reads both
//! tools' percentiles off those buckets the same way, so the ratios compare like with like.

use std::io::Write;
use std::path::Path;
use std::sync::{Arc, Barrier};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use flotilla_runtime::metrics::TaskMetrics;
use flotilla_runtime::{
    apply_rt, now_ns, CycleSpec, CycleTimer, MissPolicy, Percentiles, RtOutcome, RtRequest,
};
use serde_json::{json, Value};

use crate::conditions::Machine;
use crate::cyclictest;
use crate::stats::{ratio, show_ratio, BucketValue, UsBuckets};

/// What our timer does after a late wake-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Policy {
    /// `MissPolicy::Skip`: resume at the next future release once a release passed entirely
    /// (closest to cyclictest, which never sleeps towards a release already past).
    Skip,
    /// `MissPolicy::Continue`: run every late release back to back.
    Continue,
}

/// Options of `flotilla-bench timer`.
#[derive(Debug, Clone, Args)]
pub struct TimerArgs {
    /// SCHED_FIFO priority of every timer thread (cyclictest -p).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// Period in microseconds (cyclictest -i).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// Seconds per tool, split in `--segments` parts (cyclictest -D per part).
    #[arg(long, default_value_t = 30)]
    pub duration: u64,
    /// Parts per tool, alternating ours, cyclictest, ours, ... (2: halves).
    #[arg(long, default_value_t = 2)]
    pub segments: u64,
    /// Timer threads per tool (cyclictest -t).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Histogram length in microseconds (cyclictest -h); later wake-ups count as overflows.
    #[arg(long, default_value_t = 20_000)]
    pub hist_us: usize,
    /// Do not run cyclictest (only our figures are printed).
    #[arg(long)]
    pub no_cyclictest: bool,
    /// Do not try `apt-get install -y rt-tests` when cyclictest is missing.
    #[arg(long)]
    pub no_install: bool,
    /// Do not hold /dev/cpu_dma_latency at 0 during our halves, and pass `--laptop` to
    /// cyclictest so that it does not either.
    #[arg(long)]
    pub no_pm_qos: bool,
    /// Our timer's miss policy.
    #[arg(long, value_enum, default_value = "skip")]
    pub policy: Policy,
}

/// Holds a PM QoS CPU latency request of 0 us while alive, as cyclictest does.
struct PmQos {
    _file: std::fs::File,
}

impl PmQos {
    fn hold_zero() -> Result<PmQos> {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .context("opening /dev/cpu_dma_latency")?;
        f.write_all(&0i32.to_ne_bytes())
            .context("writing 0 to /dev/cpu_dma_latency")?;
        Ok(PmQos { _file: f })
    }
}

/// One segment (half) of one tool.
struct Segment {
    tool: &'static str,
    half: usize,
    seconds: u64,
    buckets: UsBuckets,
    /// Our hdrhistogram metrics (None for cyclictest).
    metrics: Option<TaskMetrics>,
    /// Our threads' RT outcome (empty for cyclictest).
    rt: Vec<RtOutcome>,
    /// How the PM QoS request went during this segment.
    pm_qos: String,
}

fn run_ours(a: &TimerArgs, half: usize, seconds: u64) -> Result<Segment> {
    let pm = if a.no_pm_qos {
        "not held (--no-pm-qos)".to_owned()
    } else {
        String::new()
    };
    let guard = if a.no_pm_qos {
        None
    } else {
        Some(PmQos::hold_zero())
    };
    let pm = match &guard {
        None => pm,
        Some(Ok(_)) => "/dev/cpu_dma_latency held at 0 us".to_owned(),
        Some(Err(e)) => format!("NOT held: {e:#}"),
    };
    let policy = match a.policy {
        Policy::Skip => MissPolicy::Skip,
        Policy::Continue => MissPolicy::Continue,
    };
    let period_ns = a.period_us * 1000;
    let barrier = Arc::new(Barrier::new(a.threads));
    let mut handles = Vec::new();
    for _ in 0..a.threads {
        let barrier = barrier.clone();
        let (prio, hist_us) = (a.priority, a.hist_us);
        handles.push(
            std::thread::Builder::new()
                .name("bench-timer".into())
                .spawn(move || {
                    let rt = apply_rt(&RtRequest {
                        cpu: None,
                        priority: (prio > 0).then_some(prio),
                        mlockall: false,
                        timer_slack_ns: Some(1),
                    });
                    let mut buckets = UsBuckets::new(hist_us);
                    barrier.wait();
                    // Like cyclictest: the first release one period after the start.
                    let epoch = now_ns() + period_ns;
                    let end = epoch + seconds * 1_000_000_000;
                    let mut timer = CycleTimer::new(
                        epoch,
                        CycleSpec {
                            period_ns,
                            phase_ns: 0,
                            deadline_ns: 0,
                            policy,
                        },
                    );
                    while timer.next_release_ns() < end {
                        let r = timer.wait_next();
                        if r.release_ns >= end {
                            break;
                        }
                        timer.complete(&r);
                        buckets.record_ns(r.wake_ns - r.release_ns);
                    }
                    (rt, buckets, timer.take_metrics())
                })
                .context("spawning a timer thread")?,
        );
    }
    let mut buckets = UsBuckets::new(a.hist_us);
    let mut metrics = TaskMetrics::new();
    let mut rts = Vec::new();
    for h in handles {
        let (rt, b, m) = h
            .join()
            .map_err(|_| anyhow::anyhow!("a timer thread panicked"))?;
        buckets.merge(&b);
        metrics.merge(&m)?;
        rts.push(rt);
    }
    drop(guard);
    Ok(Segment {
        tool: "ours",
        half,
        seconds,
        buckets,
        metrics: Some(metrics),
        rt: rts,
        pm_qos: pm,
    })
}

fn run_cyclictest(
    a: &TimerArgs,
    path: &Path,
    half: usize,
    seconds: u64,
) -> Result<(Segment, String, String)> {
    let mut args: Vec<String> = [
        "-m".to_string(),
        "-p".into(),
        a.priority.to_string(),
        "-i".into(),
        a.period_us.to_string(),
        "-d".into(),
        "0".into(),
        "-t".into(),
        a.threads.to_string(),
        "-D".into(),
        seconds.to_string(),
        "-q".into(),
        "-h".into(),
        a.hist_us.to_string(),
    ]
    .into();
    if a.no_pm_qos {
        args.push("--laptop".into());
    }
    let out = cyclictest::run(
        path,
        &args,
        std::time::Duration::from_secs(seconds),
        a.hist_us,
        a.threads,
    )?;
    let mut buckets = UsBuckets::new(a.hist_us);
    for t in &out.parsed.threads {
        buckets.merge(t);
    }
    let pm = out
        .parsed
        .dma_latency
        .clone()
        .unwrap_or_else(|| "no /dev/cpu_dma_latency line printed".into());
    Ok((
        Segment {
            tool: "cyclictest",
            half,
            seconds,
            buckets,
            metrics: None,
            rt: Vec::new(),
            pm_qos: pm,
        },
        out.command,
        out.stderr,
    ))
}

struct Figures {
    samples: u64,
    p50: Option<BucketValue>,
    p99: Option<BucketValue>,
    p999: Option<BucketValue>,
    max_us: u64,
    late: u64,
    late_share: f64,
}

fn figures(b: &UsBuckets, period_us: u64) -> Figures {
    Figures {
        samples: b.total(),
        p50: b.quantile(0.5),
        p99: b.quantile(0.99),
        p999: b.quantile(0.999),
        max_us: b.max_us,
        late: b.count_at_or_above(period_us),
        late_share: b.share_at_or_above(period_us),
    }
}

fn show(v: Option<BucketValue>) -> String {
    v.map_or_else(|| "-".into(), BucketValue::show)
}

fn exact_us(v: Option<BucketValue>) -> Option<f64> {
    match v {
        Some(BucketValue::Us(u)) => Some(u as f64),
        _ => None,
    }
}

fn fig_json(f: &Figures) -> Value {
    let q = |v: Option<BucketValue>| v.map(|v| json!(v));
    json!({
        "samples": f.samples,
        "p50_us": q(f.p50),
        "p99_us": q(f.p99),
        "p999_us": q(f.p999),
        "max_us": f.max_us,
        "later_than_period": f.late,
        "later_than_period_share": f.late_share,
    })
}

fn pct_us(p: &Percentiles) -> Value {
    let us = |v: u64| v as f64 / 1000.0;
    json!({
        "count": p.count, "min": us(p.min), "p50": us(p.p50), "p90": us(p.p90),
        "p99": us(p.p99), "p999": us(p.p999), "max": us(p.max), "mean": us(p.mean),
    })
}

fn print_row(label: &str, seconds: u64, f: &Figures) {
    println!(
        "{:<24} {:>4} {:>9} {:>7} {:>7} {:>9} {:>7} {:>8} {:>9.4}",
        label,
        seconds,
        f.samples,
        show(f.p50),
        show(f.p99),
        show(f.p999),
        f.max_us,
        f.late,
        f.late_share * 100.0
    );
}

/// Runs `flotilla-bench timer`; prints the table and returns the JSON document.
pub fn run(a: &TimerArgs) -> Result<Value> {
    if a.period_us == 0 || a.threads == 0 || a.duration == 0 || a.segments == 0 {
        bail!("--period-us, --threads, --duration and --segments must be positive");
    }
    if a.hist_us as u64 <= a.period_us {
        bail!("--hist-us must exceed --period-us (wake-ups later than the period are counted from the histogram)");
    }
    let machine = Machine::read();
    // mlockall for our side (cyclictest does its own with -m).
    let proc_rt = apply_rt(&RtRequest {
        cpu: None,
        priority: None,
        mlockall: true,
        timer_slack_ns: None,
    });
    let (ct, notes) = if a.no_cyclictest {
        (
            Err("cyclictest skipped (--no-cyclictest)".to_string()),
            Vec::new(),
        )
    } else {
        cyclictest::ensure(!a.no_install)
    };
    let ct_version = ct.as_ref().ok().map(|p| cyclictest::version(p));
    // Whole seconds per part (cyclictest -D takes whole seconds); the remainder goes to
    // the first parts.
    let k = a.segments.clamp(1, a.duration);
    let halves: Vec<u64> = (0..k)
        .map(|i| a.duration / k + u64::from(i < a.duration % k))
        .collect();
    let part = if halves.len() == 2 { "half" } else { "part" };

    println!(
        "flotilla-bench timer: release jitter (wake - release) of the runtime's CycleTimer and of cyclictest, alternating halves"
    );
    machine.print();
    for n in &notes {
        println!("# cyclictest  {n}");
    }
    match (&ct, &ct_version) {
        (Ok(p), Some(v)) => println!("# cyclictest  {} ({v})", p.display()),
        (Err(why), _) => println!("# cyclictest  NOT RUN: {why}; only our figures are printed"),
        _ => {}
    }
    println!(
        "# settings    SCHED_FIFO {}, period {} us, {} thread(s) per tool, {} s per tool in {} of {:?} s, histogram {} us, our miss policy {:?}",
        a.priority, a.period_us, a.threads, a.duration, if part == "half" { "halves" } else { "parts" }, halves, a.hist_us, a.policy
    );
    println!(
        "# ours        threads unpinned (as cyclictest without -a), mlockall {}",
        if proc_rt.mlockall_granted {
            "granted"
        } else {
            "REFUSED"
        }
    );
    let _ = std::io::stdout().flush();

    let mut segments: Vec<Segment> = Vec::new();
    let mut commands = Vec::new();
    let mut ct_stderr = Vec::new();
    for (i, &secs) in halves.iter().enumerate() {
        segments.push(run_ours(a, i + 1, secs)?);
        if let Ok(path) = &ct {
            let (seg, cmd, err) = run_cyclictest(a, path, i + 1, secs)?;
            segments.push(seg);
            commands.push(cmd);
            if !err.trim().is_empty() {
                ct_stderr.push(err.trim().to_owned());
            }
        }
    }

    // Conditions actually granted.
    let ours: Vec<&Segment> = segments.iter().filter(|s| s.tool == "ours").collect();
    let fifo_all = ours.iter().all(|s| s.rt.iter().all(|r| r.fifo_granted));
    println!(
        "# ours        SCHED_FIFO {} {}; PM QoS: {}",
        a.priority,
        if fifo_all {
            "granted to every timer thread"
        } else {
            "REFUSED to some timer thread (SCHED_OTHER)"
        },
        ours.first().map_or("", |s| s.pm_qos.as_str())
    );
    for w in ours
        .iter()
        .flat_map(|s| s.rt.iter().flat_map(|r| r.warnings.iter()))
        .collect::<std::collections::BTreeSet<_>>()
    {
        println!("# WARNING     {w}");
    }
    for c in &commands {
        println!("# ran         {c}");
    }
    if let Some(s) = segments.iter().find(|s| s.tool == "cyclictest") {
        println!("# cyclictest  {}", s.pm_qos);
    }
    for e in ct_stderr.iter().collect::<std::collections::BTreeSet<_>>() {
        println!("# cyclictest stderr: {}", e.replace('\n', " | "));
    }

    println!();
    println!(
        "{:<24} {:>4} {:>9} {:>7} {:>7} {:>9} {:>7} {:>8} {:>9}",
        "jitter (us)", "s", "wake-ups", "p50", "p99", "p99.9", "max", "> period", "> period %"
    );
    let mut seg_json = Vec::new();
    for s in &segments {
        let f = figures(&s.buckets, a.period_us);
        print_row(&format!("{} {part} {}", s.tool, s.half), s.seconds, &f);
        let mut j = json!({
            "tool": s.tool, "part": s.half, "seconds": s.seconds, "figures": fig_json(&f),
            "pm_qos": s.pm_qos,
        });
        if let Some(m) = &s.metrics {
            j["ours_hdr_ns_as_us"] = pct_us(&m.summary().jitter);
            j["ours_skipped_releases"] = json!(m.skipped);
            j["ours_deadline_misses"] = json!(m.deadline_misses);
            j["ours_rt"] = json!(s.rt);
        }
        seg_json.push(j);
    }
    let total = |tool: &str| {
        let mut b = UsBuckets::new(a.hist_us);
        let mut any = false;
        for s in segments.iter().filter(|s| s.tool == tool) {
            b.merge(&s.buckets);
            any = true;
        }
        any.then_some(b)
    };
    let ours_total = total("ours").expect("ours always runs");
    let ct_total = total("cyclictest");
    let fo = figures(&ours_total, a.period_us);
    let all = if halves.len() == 2 {
        "both halves".to_owned()
    } else {
        let n = halves.len();
        format!("all {n} part{}", if n == 1 { "" } else { "s" })
    };
    print_row(&format!("ours, {all}"), a.duration, &fo);
    let mut ours_hdr = TaskMetrics::new();
    for s in &ours {
        if let Some(m) = &s.metrics {
            ours_hdr.merge(m)?;
        }
    }
    let ours_summary = ours_hdr.summary();
    let mut result = json!({
        "bench": "timer",
        "machine": machine,
        "settings": {
            "priority": a.priority, "period_us": a.period_us, "duration_s_per_tool": a.duration,
            "parts_s": halves, "threads": a.threads, "hist_us": a.hist_us,
            "policy": format!("{:?}", a.policy).to_lowercase(), "pm_qos": !a.no_pm_qos,
        },
        "conditions": {
            "ours_fifo_granted": fifo_all,
            "ours_mlockall_granted": proc_rt.mlockall_granted,
            "ours_pm_qos": ours.first().map(|s| s.pm_qos.clone()),
            "cyclictest": match &ct { Ok(p) => json!({"path": p, "version": ct_version}), Err(e) => json!({"not_run": e}) },
            "cyclictest_commands": commands,
            "cyclictest_stderr": ct_stderr,
        },
        "segments": seg_json,
        "ours": {
            "figures": fig_json(&fo),
            "hdr_ns_as_us": pct_us(&ours_summary.jitter),
            "skipped_releases": ours_summary.skipped,
            "deadline_misses": ours_summary.deadline_misses,
        },
    });
    if let Some(ctb) = &ct_total {
        let fc = figures(ctb, a.period_us);
        print_row(&format!("cyclictest, {all}"), a.duration, &fc);
        let r = |o: Option<BucketValue>, c: Option<BucketValue>| {
            exact_us(o).zip(exact_us(c)).and_then(|(o, c)| ratio(o, c))
        };
        let r50 = r(fo.p50, fc.p50);
        let r99 = r(fo.p99, fc.p99);
        let r999 = r(fo.p999, fc.p999);
        let rmax = ratio(fo.max_us as f64, fc.max_us as f64);
        println!(
            "{:<24} {:>4} {:>9} {:>7} {:>7} {:>9} {:>7}",
            "ours / cyclictest",
            "",
            "",
            show_ratio(r50),
            show_ratio(r99),
            show_ratio(r999),
            show_ratio(rmax)
        );
        println!();
        let met = |r: Option<f64>| match r {
            Some(x) if x <= 1.2 => "met",
            Some(_) => "NOT met",
            None => "not decidable",
        };
        println!(
            "goal: ours within 1.2x cyclictest at p50: {} ({}), at p99: {} ({})",
            show_ratio(r50),
            met(r50),
            show_ratio(r99),
            met(r99)
        );
        result["cyclictest"] = json!({ "figures": fig_json(&fc) });
        result["ratio_ours_over_cyclictest"] =
            json!({"p50": r50, "p99": r99, "p999": r999, "max": rmax});
        result["goals"] = json!({
            "p50_within_1_2x": r50.map(|x| x <= 1.2),
            "p99_within_1_2x": r99.map(|x| x <= 1.2),
        });
    } else {
        println!();
        println!("goal: ours within 1.2x cyclictest: not decidable (cyclictest not run)");
        result["cyclictest"] = Value::Null;
    }
    println!(
        "(percentiles read off whole-us buckets for both tools, cyclictest's truncation; '> period' = wake-ups at least one period late; ours hdr ns p50/p99/p99.9/max = {:.1}/{:.1}/{:.1}/{:.1} us, {} releases skipped)",
        ours_summary.jitter.p50 as f64 / 1000.0,
        ours_summary.jitter.p99 as f64 / 1000.0,
        ours_summary.jitter.p999 as f64 / 1000.0,
        ours_summary.jitter.max as f64 / 1000.0,
        ours_summary.skipped
    );
    Ok(result)
}
