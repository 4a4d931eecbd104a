//! The report of the transport benchmark: the latency table, the goals and their JSON.

use flotilla_runtime::{LatencyRecorder, Percentiles};
use serde_json::{json, Value};

use crate::stats::{ratio, show_ratio};

use super::{Combo, Kind, Mode};

/// One-way latency in us from a round trip in ns.
pub(super) fn one_way_us(rtt_ns: u64) -> f64 {
    rtt_ns as f64 / 2000.0
}

fn one_way_json(p: &Percentiles) -> Value {
    json!({
        "count": p.count,
        "min": one_way_us(p.min),
        "p50": one_way_us(p.p50),
        "p90": one_way_us(p.p90),
        "p99": one_way_us(p.p99),
        "p999": one_way_us(p.p999),
        "max": one_way_us(p.max),
        "mean": one_way_us(p.mean),
    })
}

/// Prints the latency table and the goals; returns their JSON rows.
pub(super) fn table(list: &[Combo], recs: &[LatencyRecorder]) -> (Vec<Value>, Vec<Value>) {
    let pct: Vec<Percentiles> = recs.iter().map(LatencyRecorder::percentiles).collect();
    let find = |kind: Kind, size: usize, mode: Mode| {
        list.iter()
            .position(|c| *c == Combo { kind, size, mode })
            .map(|i| pct[i])
    };
    println!();
    println!(
        "{:<9} {:>7} {:<8} {:>7} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
        "transport",
        "payload",
        "mode",
        "n",
        "p50 us",
        "p99 us",
        "p99.9 us",
        "max us",
        "p50/(a)",
        "p99/(a)"
    );
    let mut rows = Vec::new();
    for (i, c) in list.iter().enumerate() {
        let p = pct[i];
        let a_ref = find(Kind::Typed, c.size, c.mode);
        let r50 = a_ref.and_then(|t| ratio(p.p50 as f64, t.p50 as f64));
        let r99 = a_ref.and_then(|t| ratio(p.p99 as f64, t.p99 as f64));
        println!(
            "{:<9} {:>5} B {:<8} {:>7} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>8} {:>8}",
            c.kind.name(),
            c.size,
            c.mode.name(),
            p.count,
            one_way_us(p.p50),
            one_way_us(p.p99),
            one_way_us(p.p999),
            one_way_us(p.max),
            show_ratio(r50),
            show_ratio(r99)
        );
        rows.push(json!({
            "transport": c.kind.arg(),
            "payload_bytes": c.size,
            "mode": c.mode.name(),
            "round_trips": p.count,
            "one_way_us": one_way_json(&p),
            "ratio_to_typed": {"p50": r50, "p99": r99},
        }));
    }
    println!();
    let mut goals = Vec::new();
    let mut sizes: Vec<usize> = list.iter().map(|c| c.size).collect();
    sizes.dedup();
    let mut modes: Vec<Mode> = list.iter().map(|c| c.mode).collect();
    modes.sort();
    modes.dedup();
    for &size in &sizes {
        for &mode in &modes {
            let Some(t) = find(Kind::Typed, size, mode) else {
                continue;
            };
            let raw = find(Kind::Raw, size, mode).and_then(|r| ratio(t.p50 as f64, r.p50 as f64));
            let uds = find(Kind::Uds, size, mode).and_then(|u| ratio(u.p50 as f64, t.p50 as f64));
            let raw_met = raw.map(|r| r <= 1.1);
            let uds_met = uds.map(|r| r >= 10.0);
            let verdict = |m: Option<bool>| match m {
                Some(true) => "met",
                Some(false) => "NOT met",
                None => "not measured",
            };
            println!(
                "goal {:>4} B {:<8}: typed/raw-iox2 p50 = {} (<= 1.10: {}); uds/typed p50 = {} (>= 10: {})",
                size,
                mode.name(),
                show_ratio(raw),
                verdict(raw_met),
                show_ratio(uds),
                verdict(uds_met)
            );
            goals.push(json!({
                "payload_bytes": size,
                "mode": mode.name(),
                "typed_over_raw_p50": raw,
                "typed_within_1_1x_raw": raw_met,
                "uds_over_typed_p50": uds,
                "typed_10x_faster_than_uds": uds_met,
            }));
        }
    }
    (rows, goals)
}
