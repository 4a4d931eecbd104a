//! The convergence lines of `flotilla sim` and `flotilla launch` (issue 15): first
//! convergence against the old last entry, per axis against the per-axis finite-time
//! bound t_ix of Lemma 3.3 with its assumption K2 >= Sigma, and the re-convergence after
//! each event (docs/paper-interpretation.md 10, 11a).

use flotilla_tasks::convergence::{ConvergenceEvent, EventKind, Uvr};
use flotilla_tasks::metrics::ControlMetrics;

use crate::config::Config;

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.3}"))
        .unwrap_or_else(|| "never".into())
}

fn secs(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.3} s"))
        .unwrap_or_else(|| "never".into())
}

fn pct(x: Option<f64>) -> String {
    x.map(|v| format!("{:.1} %", v * 100.0))
        .unwrap_or_else(|| "-".into())
}

/// An event's name as printed and in the report.
pub fn event_name(k: EventKind) -> &'static str {
    match k {
        EventKind::DisturbanceStep => "disturbance step",
        EventKind::Stall => "stall",
        EventKind::Failsafe => "fail-safe episode",
    }
}

/// One line per event: when, how long, and the observers' re-convergence after it.
pub fn event_line(e: &ConvergenceEvent) -> String {
    let when = if e.end_s > e.start_s {
        format!(
            "{:.3}-{:.3} s ({:.0} ms)",
            e.start_s,
            e.end_s,
            (e.end_s - e.start_s) * 1e3
        )
    } else {
        format!("{:.3} s", e.start_s)
    };
    format!(
        "{} at {when}: DO re-converged {} after it, HGO {}",
        event_name(e.kind),
        secs(e.do_reconverged_s),
        secs(e.hgo_reconverged_s)
    )
}

/// The axes where K2 < Sigma (Lemma 3.3's assumption fails).
pub fn k2_failing(k: &Uvr) -> Vec<&'static str> {
    ["surge", "sway", "yaw"]
        .into_iter()
        .zip(k.get())
        .filter(|(_, x)| x.is_some_and(|x| x < 1.0))
        .map(|(n, _)| n)
        .collect()
}

/// Prints the fleet's convergence figures (the worst vessel's), the per-axis t_ix with
/// the lemma's assumption, and the events.
pub fn print_convergence(cfg: &Config, m: &ControlMetrics) {
    print_figures(cfg, m);
    print_event_list(m);
}

/// [`print_convergence`] without the events (a launch prints them with their timing).
pub fn print_figures(cfg: &Config, m: &ControlMetrics) {
    let c = &m.convergence;
    let p = &cfg.metrics;
    println!(
        "observers: first convergence held for {} ms in per-axis bands (DO {:?} N, N, N m; HGO {:?} m/s, m/s, rad/s)",
        p.dwell_s * 1e3,
        crate::record_events::resolved_metrics(cfg).do_band,
        p.hgo_band
    );
    println!(
        "  DO {} (last entry into {} N: {}), in band {} of the time after; HGO {} (last entry into {}: {}), in band {}",
        secs(m.do_convergence_s),
        p.do_tolerance,
        secs(c.do_last_entry_s),
        pct(c.do_in_band_fraction),
        secs(m.hgo_convergence_s),
        p.hgo_tolerance,
        secs(c.hgo_last_entry_s),
        pct(c.hgo_in_band_fraction)
    );
    let row = |name: &str, v: [Option<f64>; 3]| {
        println!(
            "  {name:<22} {:>8} {:>8} {:>8}",
            opt(v[0]),
            opt(v[1]),
            opt(v[2])
        );
    };
    println!(
        "  {:<22} {:>8} {:>8} {:>8}",
        "per axis", "surge", "sway", "yaw"
    );
    row("DO converged (s)", c.do_convergence_axis_s.get());
    row("t_ix, Lemma 3.3 (s)", c.t_ix_axis_s.get());
    row("HGO converged (s)", c.hgo_convergence_axis_s.get());
    let k = c.t_ix_k2_over_sigma.get();
    let f = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:.2}"));
    println!(
        "  {:<22} {:>8} {:>8} {:>8}",
        "K2 / Sigma",
        f(k[0]),
        f(k[1]),
        f(k[2])
    );
    let failing = k2_failing(&c.t_ix_k2_over_sigma);
    if failing.is_empty() {
        println!("  Lemma 3.3 assumes K2 >= Sigma (eq 61): it holds on every disturbed axis (scalar t_ix {}, smallest K1 with the largest inertia)", opt(m.t_ix_s));
    } else {
        println!(
            "  Lemma 3.3 assumes K2 >= Sigma (eq 61): it does NOT hold on {}, so t_ix there is the formula's value, not a guarantee (scalar t_ix {}, smallest K1 with the largest inertia)",
            failing.join(", "),
            opt(m.t_ix_s)
        );
    }
}

fn print_event_list(m: &ControlMetrics) {
    let c = &m.convergence;
    if c.events.is_empty() {
        println!("  events: none");
    } else {
        println!("  events ({}):", c.events.len());
        for e in &c.events {
            println!("    {}", event_line(e));
        }
        if c.events_dropped > 0 {
            println!("    ... and {} more not kept", c.events_dropped);
        }
    }
}

/// The convergence section of `report.md`: first convergence against the last entry, the
/// true against the measured ratio, per-axis convergence against t_ix with K2/Sigma, and
/// the events (with the timing until re-convergence for a launch).
pub fn markdown(m: &ControlMetrics, timing: Option<&[crate::report::EventTiming]>) -> String {
    let c = &m.convergence;
    let mut out = String::from("\n## Convergence and events\n\n");
    out += &format!(
        "DO first converged {} (last entry into the old single tolerance {}), in band {} of the time after; HGO {} (last entry {}), in band {}. Constraint ratio of the true pose {:.4}, of the measured errors {:.4}.\n\n",
        secs(m.do_convergence_s),
        secs(c.do_last_entry_s),
        pct(c.do_in_band_fraction),
        secs(m.hgo_convergence_s),
        secs(c.hgo_last_entry_s),
        pct(c.hgo_in_band_fraction),
        m.true_constraint_ratio,
        m.constraint_ratio
    );
    out += "| per axis | surge | sway | yaw |\n|---|---|---|---|\n";
    let f = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{x:.3}"));
    for (name, v) in [
        ("DO converged (s)", c.do_convergence_axis_s),
        ("t_ix, Lemma 3.3 (s)", c.t_ix_axis_s),
        ("HGO converged (s)", c.hgo_convergence_axis_s),
        (
            "K2 / Sigma (>= 1: the lemma's assumption holds)",
            c.t_ix_k2_over_sigma,
        ),
    ] {
        let [a, b, d] = v.get();
        out += &format!("| {name} | {} | {} | {} |\n", f(a), f(b), f(d));
    }
    let failing = k2_failing(&c.t_ix_k2_over_sigma);
    if !failing.is_empty() {
        out += &format!(
            "\nK2 < Sigma on {}: t_ix there is the formula's value, not a guarantee.\n",
            failing.join(", ")
        );
    }
    match timing {
        Some(t) if !t.is_empty() => {
            out += "\n| event | start s | end s | DO re-converged s | HGO re-converged s | misses until then | worst jitter ms |\n|---|---|---|---|---|---|---|\n";
            for e in t {
                out += &format!(
                    "| {} | {:.3} | {:.3} | {} | {} | {} | {:.1} |\n",
                    event_name(e.kind),
                    e.start_s,
                    e.end_s,
                    f(e.do_reconverged_s),
                    f(e.hgo_reconverged_s),
                    e.deadline_misses,
                    e.worst_jitter_ns as f64 / 1e6
                );
            }
        }
        _ if !c.events.is_empty() => {
            out += "\n| event | start s | end s | DO re-converged s | HGO re-converged s |\n|---|---|---|---|---|\n";
            for e in &c.events {
                out += &format!(
                    "| {} | {:.3} | {:.3} | {} | {} |\n",
                    event_name(e.kind),
                    e.start_s,
                    e.end_s,
                    f(e.do_reconverged_s),
                    f(e.hgo_reconverged_s)
                );
            }
        }
        _ => out += "\nNo events (disturbance steps, stalls, fail-safe episodes).\n",
    }
    out
}
