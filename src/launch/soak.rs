//! `flotilla soak`'s verdicts ([`SoakReport`]): no process died, memory and descriptors
//! flat, nothing lost beyond what lateness explains, the barrier held, the miss rate.

use flotilla_runtime::app::TaskResult;
use flotilla_runtime::launch::{Outage, ResourceCheck};

use super::{Ending, SoakOptions};
use crate::config::Config;
use crate::exec::graph;
use crate::report::{Growth, SoakCheck, SoakReport};

/// The soak verdicts: each check with its figures.
#[allow(clippy::too_many_arguments)]
pub(super) fn soak_checks(
    o: &SoakOptions,
    cfg: &Config,
    ending: &Ending,
    results: &[(String, Option<TaskResult>)],
    checks: &[ResourceCheck],
    outages: &[Outage],
    cycles: u64,
    misses: u64,
    fleet: Option<&flotilla_tasks::metrics::ControlMetrics>,
    true_ratio: Option<f64>,
) -> (SoakReport, bool) {
    let mut out = Vec::new();
    let mut add = |name: &str, pass: bool, detail: String| {
        out.push(SoakCheck {
            name: name.into(),
            pass,
            detail,
        })
    };
    let all_done = results
        .iter()
        .all(|(_, r)| r.as_ref().is_some_and(|r| r.completed));
    let deaths = outages.iter().filter(|o| o.died).count();
    add(
        "no process died",
        (*ending == Ending::Completed || ending.is_verdict()) && all_done && deaths == 0,
        format!(
            "outcome {ending:?}, {deaths} deaths (restarted), {} of {} tasks ran to the end",
            results
                .iter()
                .filter(|(_, r)| r.as_ref().is_some_and(|r| r.completed))
                .count(),
            results.len()
        ),
    );
    // Memory and descriptors: first check against last. A drain task (the recorder) may
    // also grow by its backlog's bound: its queues fill up to its rings' depth when one
    // input falls behind the others (a stall of the host), which is a bound, not a leak.
    let backlog_kib = drain_backlog_kib(cfg);
    let (first, last) = (checks.first(), checks.last());
    let mut growth = Vec::new();
    let mut mem_ok = checks.len() >= 2;
    let span_h = match (first, last) {
        (Some(a), Some(b)) => (b.t_s - a.t_s) / 3600.0,
        _ => 0.0,
    };
    if let (Some(a), Some(b)) = (first, last) {
        for ((name, x), (_, y)) in a.tasks.iter().zip(&b.tasks) {
            match (x, y) {
                (Some((r0, f0)), Some((r1, f1))) => {
                    let dr = *r1 as i64 - *r0 as i64;
                    let df = *f1 as i64 - *f0 as i64;
                    let allowed = o.max_rss_growth_kib + backlog_kib(name);
                    mem_ok &= dr <= allowed as i64 && df <= 0;
                    growth.push(Growth {
                        task: name.clone(),
                        rss_kib_first: *r0,
                        rss_kib_last: *r1,
                        rss_growth_kib: dr,
                        rss_growth_kib_per_hour: if span_h > 0.0 {
                            dr as f64 / span_h
                        } else {
                            0.0
                        },
                        fds_first: *f0,
                        fds_last: *f1,
                    });
                }
                _ => mem_ok = false,
            }
        }
    }
    let worst = growth.iter().map(|g| g.rss_growth_kib).max().unwrap_or(0);
    add(
        "memory and descriptors flat",
        mem_ok,
        format!(
            "{} checks; worst resident growth {worst} KiB (limit {}, plus the recorder's backlog bound {} KiB), descriptors unchanged: {}",
            checks.len(),
            o.max_rss_growth_kib,
            results.iter().map(|(n, _)| backlog_kib(n)).max().unwrap_or(0),
            growth.iter().all(|g| g.fds_first == g.fds_last)
        ),
    );
    // Samples: every gap in a stream is explained by lateness somewhere (a miss or a stale
    // read). The recorder (a drain task) is counted apart: it is fed through rings, and what
    // it loses it lost by falling more than a ring behind.
    let g = graph::graph(cfg).ok();
    let drain_of = |name: &str| {
        g.as_ref()
            .is_some_and(|g| g.find(name).is_some_and(|i| g.spec.tasks[i].drain))
    };
    let lost: u64 = results
        .iter()
        .filter(|(n, _)| !drain_of(n))
        .filter_map(|(_, r)| r.as_ref().map(|r| r.lost_inputs))
        .sum();
    let recorder_lost: u64 = results
        .iter()
        .filter(|(n, _)| drain_of(n))
        .filter_map(|(_, r)| r.as_ref().map(|r| r.lost_inputs))
        .sum();
    add(
        "the recorder kept every sample",
        recorder_lost == 0,
        format!("{recorder_lost} samples overwritten in the recorder's rings before it took them"),
    );
    let stale: u64 = results
        .iter()
        .filter_map(|(_, r)| r.as_ref().map(|r| r.metrics.stale_inputs))
        .sum();
    let skipped: u64 = results
        .iter()
        .filter_map(|(_, r)| r.as_ref().map(|r| r.metrics.skipped))
        .sum();
    // Each late release of a consumer can miss one sample on each of its inputs, and each
    // late release of a producer (a backlog published back to back) one sample for each
    // of its readers.
    let bound: u64 = match &g {
        Some(g) => results
            .iter()
            .filter_map(|(name, r)| Some((g.find(name)?, r.as_ref()?)))
            .map(|(i, r)| {
                let m = &r.metrics;
                let late = m.deadline_misses + m.skipped;
                g.inputs[i].len() as u64 * (late + m.stale_inputs)
                    + g.consumers(i).len() as u64 * late
            })
            .sum(),
        None => misses + stale + skipped,
    };
    add("no sample lost beyond misses and stale inputs", lost <= bound, format!("{lost} samples overwritten unseen, at most {bound} explained by lateness; {misses} misses, {skipped} skipped releases, {stale} stale inputs counted"));
    // The recorder's true ratio: sensor noise inflates the measured one (issue 15).
    let ratio = fleet
        .map(|f| f.true_constraint_ratio)
        .unwrap_or(f64::INFINITY);
    let true_ratio = true_ratio.unwrap_or(0.0);
    let worst = if ratio.is_nan() || true_ratio.is_nan() {
        f64::INFINITY
    } else {
        ratio.max(true_ratio)
    };
    add(
        "barrier constraint held",
        worst < 1.0,
        format!(
            "max |z|/bound = {worst:.4} (recorded true state {ratio:.4}, at the plant {true_ratio:.4})"
        ),
    );
    let ppm = if cycles > 0 {
        misses as f64 * 1e6 / cycles as f64
    } else {
        f64::INFINITY
    };
    add(
        "deadline-miss rate",
        ppm <= o.max_miss_ppm,
        format!(
            "{misses} misses in {cycles} cycles = {ppm:.0} per million (limit {})",
            o.max_miss_ppm
        ),
    );
    let pass = out.iter().all(|c| c.pass);
    (
        SoakReport {
            duration_s: cfg.duration,
            checks: out,
            resources: checks.to_vec(),
            growth,
            misses_per_million: ppm.is_finite().then_some(ppm),
            lost_inputs: lost,
        },
        pass,
    )
}

/// The soak's timing-budget check: every margin of `report.json` `margins` at least
/// `budget.min_margin` (docs/report-format.md, "Timing margins"). Appended to `section`.
pub(super) fn margin_check(
    cfg: &Config,
    margins: Option<&crate::budget::Margins>,
    mut section: SoakReport,
    pass: bool,
) -> (SoakReport, bool) {
    let min = cfg.budget.min_margin;
    let (ok, detail) = match margins {
        Some(m) => {
            let below = m.below();
            let lines = m.lines().join("; ");
            if below.is_empty() {
                (true, format!("every margin at least {min}x: {lines}"))
            } else {
                (
                    false,
                    format!(
                        "the {} margin{} below budget.min_margin = {min}x: {lines}",
                        below.join(" and "),
                        if below.len() > 1 { "s are" } else { " is" }
                    ),
                )
            }
        }
        None if min == 0.0 => (true, "no margins computed, none required".into()),
        None => (
            !cfg.budget.search,
            if cfg.budget.search {
                "no margins: the plant or the recorder left no result".into()
            } else {
                "not checked: budget.search = false".into()
            },
        ),
    };
    section.checks.push(SoakCheck {
        name: "timing margins".into(),
        pass: ok,
        detail,
    });
    (section, pass && ok)
}

/// Per task name, the backlog a drain task may hold by design (KiB; 0 for other tasks),
/// from [`flotilla_runtime::graph::Graph::drain_backlog_bytes`] and the built tasks' block
/// sizes.
fn drain_backlog_kib(cfg: &Config) -> impl Fn(&str) -> u64 {
    let env = crate::paper::env(None, None);
    let bound: Vec<(String, u64)> =
        match flotilla_runtime::app::build::<crate::paper::Paper>(cfg, &env) {
            Ok((g, tasks)) => {
                let sizes: Vec<usize> = tasks.iter().map(|t| t.output_type().size).collect();
                g.spec
                    .tasks
                    .iter()
                    .enumerate()
                    .filter(|(_, t)| t.drain)
                    .map(|(c, t)| {
                        let kib = g.drain_backlog_bytes(c, &sizes).div_ceil(1024);
                        (t.name.clone(), kib as u64)
                    })
                    .collect()
            }
            Err(_) => Vec::new(),
        };
    move |name: &str| {
        bound
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0, |(_, kib)| *kib)
    }
}
