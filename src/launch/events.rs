//! The launch report's events (issue 15): each event the recorder found in the graph run
//! (a disturbance step, a stall, a fail-safe episode), the observers' re-convergence
//! after it, and the deadline misses and worst jitter of every task from its start to
//! that re-convergence (docs/report-format.md, `timing_vs_convergence.events`).

use flotilla_runtime::app::TaskResult;
use flotilla_tasks::metrics::ControlMetrics;

use crate::report::EventTiming;

/// Misses and worst jitter over all tasks in the timeline buckets that overlap [a, b).
pub fn window(results: &[(String, Option<TaskResult>)], a: f64, b: f64) -> (u64, u64) {
    let (mut misses, mut jitter) = (0u64, 0u64);
    for r in results.iter().filter_map(|(_, r)| r.as_ref()) {
        let tl = &r.timeline;
        if tl.misses.is_empty() || tl.bucket_s <= 0.0 {
            continue;
        }
        let first = (a.max(0.0) / tl.bucket_s) as usize;
        let end = ((b.max(a) / tl.bucket_s).ceil() as usize)
            .max(first + 1)
            .min(tl.misses.len());
        for k in first.min(end)..end {
            misses += tl.misses[k] as u64;
            jitter = jitter.max(tl.max_jitter_ns[k]);
        }
    }
    (misses, jitter)
}

/// The events of the graph run's fleet metrics with their timing; `duration` ends the
/// window of an event the observers never recovered from.
pub fn event_timing(
    fleet: Option<&ControlMetrics>,
    results: &[(String, Option<TaskResult>)],
    duration: f64,
) -> Vec<EventTiming> {
    let Some(m) = fleet else { return Vec::new() };
    m.convergence
        .events
        .iter()
        .map(|e| {
            let by = match (e.do_reconverged_s, e.hgo_reconverged_s) {
                (Some(d), Some(h)) => Some(e.end_s + d.max(h)),
                _ => None,
            };
            let (deadline_misses, worst_jitter_ns) =
                window(results, e.start_s, by.unwrap_or(duration));
            EventTiming {
                kind: e.kind,
                start_s: e.start_s,
                end_s: e.end_s,
                do_reconverged_s: e.do_reconverged_s,
                hgo_reconverged_s: e.hgo_reconverged_s,
                reconverged_by_s: by,
                deadline_misses,
                worst_jitter_ns,
            }
        })
        .collect()
}

/// The printed lines of the events (after the "before the observers converged" line).
pub fn print_events(events: &[EventTiming]) {
    if events.is_empty() {
        println!("events: none (no disturbance step, stall or fail-safe episode)");
        return;
    }
    for e in events {
        let ev = flotilla_tasks::convergence::ConvergenceEvent {
            kind: e.kind,
            start_s: e.start_s,
            end_s: e.end_s,
            do_reconverged_s: e.do_reconverged_s,
            hgo_reconverged_s: e.hgo_reconverged_s,
        };
        println!(
            "event: {}; until re-converged: {} deadline misses, worst release jitter {:.1} ms",
            crate::convergence_print::event_line(&ev),
            e.deadline_misses,
            e.worst_jitter_ns as f64 / 1e6
        );
    }
}
