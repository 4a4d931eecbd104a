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
