//! `flotilla sweep --leader-link`: the leader's link in the fleet's deployment shape
//! (`[deployment] shape = "vessels"`, docs/multi-host.md), in-process: the broadcast's
//! rate, its delay, independent losses and bursts of loss, each with the barrier ratio
//! and the DO/HGO convergence. Delays, losses and bursts are whole broadcasts (the
//! in-process executor's `transport_delay_cycles`, and stalls of the leader task of one
//! release or of a burst's length): at 20 Hz a delay step is 50 ms.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use flotilla_runtime::exec::inject::Injection;
use flotilla_runtime::hosts::{HostEntry, HostsFile, Isolation, Protocol, DEFAULT_BRIDGE_PRIORITY};
use flotilla_runtime::net::LinkFaults;

use crate::config::{Config, Shape};
use crate::exec::inprocess;
use crate::sweep::{run_flotilla, write_toml};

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
/// Probability per broadcast that a burst of losses starts with it.
pub const BURST_START: f64 = 0.05;

/// The in-process injection of one point: its broadcast rate and the leader's fault.
fn injection(factor: &str, value: f64) -> Result<(f64, Injection)> {
    let none = Injection::default();
    Ok(match factor {
        "rate" => (value, none),
        "delay" => {
            let d = value * BASE_RATE_HZ / 1e3;
            if d < 0.0 || d.fract() != 0.0 {
                bail!("leader delay {value} ms: must be a whole number of broadcasts at {BASE_RATE_HZ} Hz (0, 50, 100, ... ms)");
            }
            let inj = Injection {
                transport_delay_cycles: d as u32,
                ..none
            };
            (BASE_RATE_HZ, inj)
        }
        // A lost broadcast is a release of the leader that publishes nothing: a stall
        // of one release (the in-process `drop_prob` still leaves the dropped block's
        // content readable as a stale input).
        "loss" => (
            BASE_RATE_HZ,
            Injection {
                stall_prob: value,
                stall_cycles: 1,
                ..none
            },
        ),
        "burst" => (
            BASE_RATE_HZ,
            Injection {
                stall_prob: if value > 0.0 { BURST_START } else { 0.0 },
                stall_cycles: value as u32,
                ..none
            },
        ),
        other => bail!("unknown leader-link factor {other:?}: rate, delay, loss or burst"),
    })
}

/// Runs every point over `seeds` seeds (one for the deterministic rate and delay axes).
pub fn run(cfg: &Config, seeds: u64) -> Result<Vec<LeaderPoint>> {
    let mut base = cfg.clone();
    base.deployment.shape = Shape::Vessels;
    let mut out = Vec::new();
    let axes: [(&'static str, Vec<f64>, u64); 4] = [
        ("rate", RATES.to_vec(), 1),
        (
            "delay",
            DELAYS.map(|d| d as f64 * 1e3 / BASE_RATE_HZ).to_vec(),
            1,
        ),
        ("loss", LOSSES.to_vec(), seeds),
        ("burst", BURSTS.map(f64::from).to_vec(), seeds),
    ];
    for (factor, values, n) in axes {
        for v in values {
            let (rate, inj) = injection(factor, v)?;
            out.push(point(&base, factor, v, rate, inj, n)?);
        }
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

/// Parses `--leader-spots`: `factor=value` (rate Hz, delay ms, loss probability, burst
/// broadcasts) or `none`.
pub fn parse_spots(v: &[String]) -> Result<Vec<(&'static str, f64)>> {
    let mut out = Vec::new();
    for s in v.iter().map(|s| s.trim()) {
        if s == "none" || s.is_empty() {
            continue;
        }
        let Some((f, x)) = s.split_once('=') else {
            bail!("--leader-spots: {s:?} is not factor=value (loss=0.2, delay=100, rate=5, burst=5, or none)");
        };
        let factor = match f.trim() {
            "rate" => "rate",
            "delay" => "delay",
            "loss" => "loss",
            "burst" => "burst",
            other => bail!("--leader-spots: unknown factor {other:?} in {s:?}: must be rate, delay, loss or burst"),
        };
        let value: f64 = x
            .trim()
            .parse()
            .with_context(|| format!("--leader-spots: {x:?} in {s:?} is not a number"))?;
        let ok = match factor {
            "rate" => value > 0.0 && (1e3 / value).fract() == 0.0,
            "loss" => (0.0..=1.0).contains(&value),
            _ => value >= 0.0 && value.is_finite(),
        };
        if !ok {
            bail!("--leader-spots: {s:?}: a rate is in Hz with a whole number of ms per broadcast (5, 10, 20, 50), a loss a probability in 0..=1, a delay (ms) or burst (broadcasts) a number >= 0");
        }
        // The in-process side must be able to run it too (a delay of whole broadcasts).
        injection(factor, value).map_err(|e| anyhow::anyhow!("--leader-spots: {e}"))?;
        out.push((factor, value));
    }
    Ok(out)
}

/// A leader-link point run in real time beside its in-process value: the deployment
/// shape launched on its seven hosts (`launch --hosts`, the hosts of
/// `configs/paper-hosts.toml`), the point's fault applied by every vessel host's bridge
/// to the leader's broadcast as it arrives.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LeaderSpot {
    /// `rate`, `delay`, `loss` or `burst`.
    pub factor: &'static str,
    /// The factor's value.
    pub value: f64,
    /// The same point in-process.
    pub inprocess: LeaderPoint,
    /// How the hosts were kept apart: `netns` (root) or `none` (processes over loopback).
    pub isolation: &'static str,
    /// The run's folder.
    pub run: String,
    /// The run's outcome (`completed`, or why not).
    pub outcome: String,
    /// Every vessel's verdict held (the launcher's per-vessel verdict).
    pub parts_held: Option<bool>,
    /// The plant's max |z| / bound of the true pose.
    pub true_constraint_ratio: f64,
    /// The fleet's DO convergence time (s; None: never).
    pub do_convergence_s: Option<f64>,
    /// The fleet's HGO convergence time (s; None: never).
    pub hgo_convergence_s: Option<f64>,
    /// The largest age of the leader's state a controller used (s).
    pub age_max_s: f64,
    /// Leader broadcasts the vessel bridges dropped by the injected loss and bursts.
    pub leader_injected_lost: u64,
    /// Leader broadcasts the vessel bridges forwarded to their hosts.
    pub leader_arrived: u64,
    /// The plant's fail-safe engagements (commands late for the sea).
    pub failsafe_engagements: u64,
}

/// The hosts file of a spot check: leader, sea and one host per vessel, the fault on the
/// leader's topic into every vessel host.
fn spot_hosts(n: usize, isolation: Isolation, fault: LinkFaults) -> HostsFile {
    let mut hosts = vec![
        HostEntry {
            name: "leader".into(),
            tasks: vec!["leader".into()],
            rate_kbit: None,
        },
        HostEntry {
            name: "sea".into(),
            tasks: ["plant", "port.*", "uplink.*", "recorder"]
                .map(String::from)
                .to_vec(),
            rate_kbit: None,
        },
    ];
    for i in 0..n {
        hosts.push(HostEntry {
            name: format!("vessel{i}"),
            tasks: ["sensor", "observer", "controller", "telemetry"]
                .map(|k| format!("{k}.{i}"))
                .to_vec(),
            rate_kbit: None,
        });
    }
    HostsFile {
        isolation,
        protocol: Protocol::Tcp,
        // As configs/paper-hosts.toml (docs/multi-host.md, the bridges' cycle).
        bridge_period_us: 1000,
        bridge_priority: DEFAULT_BRIDGE_PRIORITY,
        bridge_cpu: None,
        links: vec![fault],
        hosts,
        config: Some("config.toml".into()),
    }
}

/// The bridges' fault of a point (on the leader's topic, into the vessel hosts).
fn link_fault(n: usize, factor: &str, value: f64) -> LinkFaults {
    let mut f = LinkFaults {
        topics: vec!["leader".into()],
        hosts: (0..n).map(|i| format!("vessel{i}")).collect(),
        ..LinkFaults::default()
    };
    match factor {
        "delay" => f.delay_us = value * 1e3,
        "loss" => f.loss = value,
        "burst" if value > 0.0 => {
            f.burst_prob = BURST_START;
            f.burst_len = value as u32;
        }
        _ => {}
    }
    f
}

/// Runs one spot check in `dir/leader-spot/<factor>-<value>`.
pub fn spot_check(
    cfg: &Config,
    factor: &'static str,
    value: f64,
    seeds: u64,
    dir: &Path,
) -> Result<LeaderSpot> {
    let (rate, inj) = injection(factor, value)?;
    let mut base = cfg.clone();
    base.deployment.shape = Shape::Vessels;
    let inprocess = point(&base, factor, value, rate, inj, seeds)?;
    let mut c = base.clone();
    c.deployment.rate_hz_set(rate);
    c.validate("the leader spot check's configuration")?;
    let n = c.vessels.len();
    // Namespaces need root; without, the hosts are processes over loopback (what
    // passes between them still goes over Zenoh, through the bridges that inject).
    let (isolation, iso) = match flotilla_runtime::hosts::netns::need_root() {
        Ok(()) => (Isolation::Netns, "netns"),
        Err(_) => (Isolation::None, "none"),
    };
    let spot = dir.join("leader-spot").join(format!("{factor}-{value}"));
    std::fs::create_dir_all(&spot).with_context(|| format!("cannot create {}", spot.display()))?;
    write_toml(&spot.join("config.toml"), &c)?;
    let hosts_path = spot.join("hosts.toml");
    write_toml(
        &hosts_path,
        &spot_hosts(n, isolation, link_fault(n, factor, value)),
    )?;
    let run: PathBuf = spot.join("run");
    let log = spot.join("launch.log");
    let args = [
        "launch".as_ref(),
        "--hosts".as_ref(),
        hosts_path.as_os_str(),
        "--out".as_ref(),
        run.as_os_str(),
    ];
    let limit = Duration::from_secs_f64(c.duration + 120.0);
    // A run that did not complete still has its report (the outcome says why).
    run_flotilla(
        &args,
        &log,
        limit,
        &format!("the leader spot check {factor}={value}"),
    )?;
    let path = run.join("report.json");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).with_context(|| {
            format!(
                "the leader spot check {factor}={value} wrote no {} (log: {})",
                path.display(),
                log.display()
            )
        })?)
        .with_context(|| format!("{} is not JSON", path.display()))?;
    summarise(factor, value, inprocess, iso, &run, &r)
}

/// The spot check's figures from its multi-host report.
fn summarise(
    factor: &'static str,
    value: f64,
    inprocess: LeaderPoint,
    isolation: &'static str,
    run: &Path,
    r: &serde_json::Value,
) -> Result<LeaderSpot> {
    let tasks = r["tasks"].as_array().context("the report has no tasks")?;
    let extras = |name: &str| {
        tasks
            .iter()
            .find(|t| t["name"] == name)
            .map(|t| &t["extras"])
            .with_context(|| format!("the report has no task {name}"))
    };
    let plant = extras("plant")?;
    let fleet = &extras("recorder")?["fleet"];
    let age_max_s = tasks
        .iter()
        .filter(|t| {
            t["name"]
                .as_str()
                .is_some_and(|s| s.starts_with("controller."))
        })
        .filter_map(|t| t["extras"]["age_max_s"].as_f64())
        .fold(0.0, f64::max);
    let (mut lost, mut arrived) = (0, 0);
    for h in r["hosts"].as_array().into_iter().flatten() {
        for e in h["bridge"]["edges"].as_array().into_iter().flatten() {
            if e["topic"] == "leader" && e["direction"] == "receive" {
                lost += e["injected_lost"].as_u64().unwrap_or(0)
                    + e["injected_burst_lost"].as_u64().unwrap_or(0);
                arrived += e["forwarded"].as_u64().unwrap_or(0);
            }
        }
    }
    Ok(LeaderSpot {
        factor,
        value,
        inprocess,
        isolation,
        run: run.display().to_string(),
        outcome: r["outcome"].as_str().unwrap_or("unknown").to_string(),
        parts_held: r["parts_held"].as_bool(),
        true_constraint_ratio: plant["true_constraint_ratio"].as_f64().unwrap_or(f64::NAN),
        do_convergence_s: fleet["do_convergence_s"].as_f64(),
        hgo_convergence_s: fleet["hgo_convergence_s"].as_f64(),
        age_max_s,
        leader_injected_lost: lost,
        leader_arrived: arrived,
        failsafe_engagements: plant["failsafe_engagements"].as_u64().unwrap_or(0),
    })
}

/// Prints the spot checks beside their in-process points.
pub fn print_spots(spots: &[LeaderSpot]) {
    if spots.is_empty() {
        return;
    }
    let opt = |x: Option<f64>| x.map_or("never".into(), |v| format!("{v:.3}"));
    println!("leader link in real time (the deployment shape on its seven hosts, the fault applied by each vessel host's bridge to the leader's broadcast):");
    println!(
        "{:>6} {:>7} | {:>9} {:>7} {:>8} | {:>9} {:>7} {:>8} {:>8} {:>9} {:>8} {:>10}",
        "factor",
        "value",
        "ratio",
        "DO s",
        "age max",
        "ratio",
        "DO s",
        "age max",
        "lost",
        "arrived",
        "failsafe",
        "outcome"
    );
    for c in spots {
        println!(
            "{:>6} {:>7} | {:>9.4} {:>7} {:>8.3} | {:>9.4} {:>7} {:>8.3} {:>8} {:>9} {:>8} {:>10}",
            c.factor,
            c.value,
            c.inprocess.constraint_ratio_max,
            opt(c.inprocess.do_convergence_s),
            c.inprocess.age_max_s,
            c.true_constraint_ratio,
            opt(c.do_convergence_s),
            c.age_max_s,
            c.leader_injected_lost,
            c.leader_arrived,
            c.failsafe_engagements,
            c.outcome
        );
    }
    println!(
        "(left: in-process; right: real time, isolation {}; run folders in leader-spot/)",
        spots[0].isolation
    );
}

#[cfg(test)]
mod tests {
    #[test]
    fn leader_spots_parse_and_bad_ones_name_the_value() {
        let p =
            |v: &[&str]| super::parse_spots(&v.iter().map(|x| x.to_string()).collect::<Vec<_>>());
        assert_eq!(
            p(&["loss=0.2", "delay=100", "rate=5", "burst=5"]).unwrap(),
            vec![
                ("loss", 0.2),
                ("delay", 100.0),
                ("rate", 5.0),
                ("burst", 5.0)
            ]
        );
        assert!(p(&["none"]).unwrap().is_empty());
        for (bad, says) in [
            ("loss=1.5", "loss=1.5"),
            ("delay=30", "delay 30"),
            ("rate=7", "rate=7"),
            ("jitter=3", "unknown factor"),
            ("loss", "not factor=value"),
            ("loss=x", "not a number"),
        ] {
            let e = format!("{:#}", p(&[bad]).unwrap_err());
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_spot_puts_its_fault_on_the_leader_topic_into_every_vessel_host() {
        let f = super::link_fault(5, "burst", 5.0);
        assert_eq!(f.topics, vec!["leader".to_string()]);
        assert_eq!(f.hosts.len(), 5);
        assert_eq!((f.burst_prob, f.burst_len), (super::BURST_START, 5));
        assert_eq!(super::link_fault(5, "delay", 100.0).delay_us, 100_000.0);
        let h = super::spot_hosts(5, flotilla_runtime::hosts::Isolation::None, f);
        // The hosts and bridge cycle of configs/paper-hosts.toml, which the docs name.
        let paper: flotilla_runtime::hosts::HostsFile =
            toml::from_str(include_str!("../configs/paper-hosts.toml")).unwrap();
        assert_eq!(h.hosts, paper.hosts);
        assert_eq!(h.bridge_period_us, paper.bridge_period_us);
        assert_eq!(h.bridge_priority, paper.bridge_priority);
        // What it writes is a hosts file that loads.
        let text = toml::to_string(&h).unwrap();
        let back: flotilla_runtime::hosts::HostsFile = toml::from_str(&text).unwrap();
        assert_eq!(back, h);
    }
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
