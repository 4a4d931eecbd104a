//! The report of the wake-ring benchmark: the table of hop and round times and its JSON rows.

use anyhow::{Context, Result};
use flotilla_runtime::{LatencyRecorder, Percentiles};
use serde_json::{json, Value};

use super::session::Segment;
use super::{RingArgs, WakeKind};
use crate::stats::median;

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// Prints the table of hop and round times; returns its JSON rows.
pub(super) fn table(a: &RingArgs, kinds: &[WakeKind], segments: &[Segment]) -> Result<Vec<Value>> {
    println!();
    println!(
        "{:<10} {:>5} {:>12} {:>12} {:>13} {:>13} {:>11} {:>11} {:>11}",
        "wake",
        "reps",
        "hop us med",
        "hop us min",
        "round us med",
        "round us min",
        "round p50",
        "round p99",
        "round max"
    );
    let mut rows = Vec::new();
    for &kind in kinds {
        let segs: Vec<&Segment> = segments.iter().filter(|s| s.kind == kind).collect();
        let per_round: Vec<f64> = segs
            .iter()
            .map(|s| s.wall_ns as f64 / a.rounds as f64 / 1000.0)
            .collect();
        let per_hop: Vec<f64> = per_round.iter().map(|r| r / a.procs as f64).collect();
        let mut pooled = LatencyRecorder::new();
        for s in &segs {
            pooled
                .merge(&s.rounds)
                .context("merging round histograms")?;
        }
        let p: Percentiles = pooled.percentiles();
        let round_med = median(per_round.clone());
        let round_min = per_round.iter().copied().fold(f64::INFINITY, f64::min);
        let hop_med = median(per_hop.clone());
        let hop_min = per_hop.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{:<10} {:>5} {:>12.2} {:>12.2} {:>13.2} {:>13.2} {:>11.2} {:>11.2} {:>11.2}",
            kind.name(),
            segs.len(),
            hop_med,
            hop_min,
            round_med,
            round_min,
            us(p.p50),
            us(p.p99),
            us(p.max)
        );
        rows.push(json!({
            "wake": kind.name(),
            "reps": segs.len(),
            "hop_us": {"median": hop_med, "min": hop_min, "per_rep": per_hop},
            "round_us": {"median": round_med, "min": round_min, "per_rep": per_round},
            "round_distribution_us": {
                "count": p.count,
                "min": us(p.min),
                "p50": us(p.p50),
                "p90": us(p.p90),
                "p99": us(p.p99),
                "p999": us(p.p999),
                "max": us(p.max),
                "mean": us(p.mean),
            },
        }));
    }

    Ok(rows)
}
