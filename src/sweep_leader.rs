//! `flotilla sweep --leader-link`: the leader's link in the fleet's deployment shape
//! (`[deployment] shape = "vessels"`, docs/multi-host.md), in-process: the broadcast's
//! rate, its delay, independent losses and bursts of loss, each with the barrier ratio
//! and the DO/HGO convergence. Delays, losses and bursts are whole broadcasts (the
//! in-process executor's `transport_delay_cycles`, and stalls of the leader task of one
//! release or of a burst's length): at 20 Hz a delay step is 50 ms.

use anyhow::Result;
use flotilla_runtime::exec::inject::Injection;

use crate::config::{Config, Shape};
use crate::exec::inprocess;

/// One point of the leader-link axis.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LeaderPoint {
    /// `rate` (Hz), `delay` (ms), `loss` (probability) or `burst` (broadcasts lost in a
    /// row, starting with probability 0.05 per broadcast).
    pub factor: &'static str,
    /// The factor's value.
    pub value: f64,
    /// The broadcast rate of the point (Hz).
    pub rate_hz: f64,
    /// Worst seed's max |z| / bound of the true pose.
    pub constraint_ratio_max: f64,
    /// Mean over the seeds of the DO's convergence time where it converged (s).
    pub do_convergence_s: Option<f64>,
    /// Seeds where the DO never converged.
    pub do_failed: u64,
    /// Mean over the seeds of the HGO's convergence time where it converged (s).
    pub hgo_convergence_s: Option<f64>,
    /// The largest age of the leader's state a controller used (s), over the seeds.
    pub age_max_s: f64,
    /// Seeds run.
    pub seeds: u64,
}

/// Broadcast rates (Hz) of the rate axis.
pub const RATES: [f64; 4] = [5.0, 10.0, 20.0, 50.0];
/// Delays (broadcasts at 20 Hz: 0 to 200 ms).
pub const DELAYS: [u32; 5] = [0, 1, 2, 3, 4];
/// Loss probabilities.
pub const LOSSES: [f64; 5] = [0.0, 0.1, 0.2, 0.3, 0.5];
/// Burst lengths (broadcasts).
pub const BURSTS: [u32; 4] = [0, 2, 5, 10];
/// The rate of the delay, loss and burst axes (Hz).
pub const BASE_RATE_HZ: f64 = 20.0;

/// Runs every point over `seeds` seeds (one for the deterministic rate and delay axes).
pub fn run(cfg: &Config, seeds: u64) -> Result<Vec<LeaderPoint>> {
    let mut base = cfg.clone();
    base.deployment.shape = Shape::Vessels;
    let mut out = Vec::new();
    for r in RATES {
        out.push(point(&base, "rate", r, r, Injection::default(), 1)?);
    }
    for d in DELAYS {
        let inj = Injection {
            transport_delay_cycles: d,
            ..Injection::default()
        };
        let ms = d as f64 * 1e3 / BASE_RATE_HZ;
        out.push(point(&base, "delay", ms, BASE_RATE_HZ, inj, 1)?);
    }
    for l in LOSSES {
        // A lost broadcast is a release of the leader that publishes nothing: a stall
        // of one release (the in-process `drop_prob` still leaves the dropped block's
        // content readable as a stale input).
        let inj = Injection {
            stall_prob: l,
            stall_cycles: 1,
            ..Injection::default()
        };
        out.push(point(&base, "loss", l, BASE_RATE_HZ, inj, seeds)?);
    }
    for b in BURSTS {
        let inj = Injection {
            stall_prob: if b > 0 { 0.05 } else { 0.0 },
            stall_cycles: b,
            ..Injection::default()
        };
        out.push(point(&base, "burst", b as f64, BASE_RATE_HZ, inj, seeds)?);
    }
    Ok(out)
}

fn point(
    base: &Config,
    factor: &'static str,
    value: f64,
    rate_hz: f64,
    inj: Injection,
    seeds: u64,
) -> Result<LeaderPoint> {
    let mut cfg = base.clone();
    cfg.deployment.rate_hz_set(rate_hz);
    let (mut ratio, mut age) = (0.0f64, 0.0f64);
    let (mut dos, mut hgos, mut do_failed) = (Vec::new(), Vec::new(), 0);
    for seed in 1..=seeds {
        cfg.study.inject = vec![Injection {
            tasks: vec!["leader".into()],
            seed,
            ..inj.clone()
        }];
        let r = inprocess::run(&cfg, None)?;
        ratio = ratio.max(r.fleet.true_constraint_ratio);
        match r.fleet.do_convergence_s {
            Some(t) => dos.push(t),
            None => do_failed += 1,
        }
        hgos.extend(r.fleet.hgo_convergence_s);
        for s in r.leader.iter().flatten() {
            age = age.max(s.age_max_s);
        }
    }
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    Ok(LeaderPoint {
        factor,
        value,
        rate_hz,
        constraint_ratio_max: ratio,
        do_convergence_s: mean(&dos),
        do_failed,
        hgo_convergence_s: mean(&hgos),
        age_max_s: age,
        seeds,
    })
}

/// Prints the table.
pub fn print(points: &[LeaderPoint]) {
    let opt = |x: Option<f64>| x.map_or("never".into(), |v| format!("{v:.3}"));
    println!("leader link (deployment shape, in-process; delays, losses and bursts at {BASE_RATE_HZ} Hz):");
    println!(
        "{:>6} {:>7} {:>7} {:>10} {:>8} {:>9} {:>8} {:>9}",
        "factor", "value", "rate", "ratio max", "DO s", "DO fails", "HGO s", "age max"
    );
    for p in points {
        println!(
            "{:>6} {:>7} {:>7} {:>10.4} {:>8} {:>6}/{} {:>8} {:>9.3}",
            p.factor,
            p.value,
            p.rate_hz,
            p.constraint_ratio_max,
            opt(p.do_convergence_s),
            p.do_failed,
            p.seeds,
            opt(p.hgo_convergence_s),
            p.age_max_s
        );
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_axis_runs_and_the_age_follows_the_rate_and_the_faults() {
        let mut cfg = crate::config::Config::paper();
        cfg.duration = 1.0;
        let p = super::run(&cfg, 2).unwrap();
        assert_eq!(p.len(), 4 + 5 + 5 + 4);
        let of = |f: &str, v: f64| p.iter().find(|x| x.factor == f && x.value == v).unwrap();
        for r in super::RATES {
            // Over the delay edge a broadcast is used up to one period and one step late.
            let a = of("rate", r).age_max_s;
            assert!((a - 1.0 / r).abs() < 1.5e-3, "rate {r}: age {a}");
        }
        assert!(of("delay", 200.0).age_max_s > of("delay", 0.0).age_max_s + 0.19);
        assert!(of("burst", 10.0).age_max_s > 0.5, "{:?}", of("burst", 10.0));
        assert!(of("loss", 0.5).age_max_s > of("loss", 0.0).age_max_s);
        assert!(p
            .iter()
            .all(|x| x.constraint_ratio_max.is_finite() && x.constraint_ratio_max > 0.0));
    }
}
