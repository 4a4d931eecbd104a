//! Flotilla's benchmarks. `cargo run --release -p flotilla-bench -- <name>`; see
//! docs/BENCHMARKS.md for each command, its conditions and the latest figures.

mod chain;
mod conditions;
mod cyclictest;
mod direct;
mod floor;
mod freeze;
mod graph;
mod graphrun;
mod live;
mod memory;
mod ring;
mod scale;
mod stats;
mod throughput;
mod timer;
mod transport;
mod zenoh;

use anyhow::Result;
use clap::{Parser, Subcommand};
use flotilla::config::Config;
use flotilla::exec::inprocess;
use serde_json::json;
use stats::median;

#[derive(Parser)]
#[command(name = "flotilla-bench", about = "Flotilla benchmarks")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Write the results as JSON to this file.
    #[arg(long, global = true)]
    json: Option<std::path::PathBuf>,
}

#[derive(Subcommand)]
enum Cmd {
    /// In-process executor: the paper's setup (5 vessels, 20 s at 1 kHz), and cost against N.
    Inprocess {
        /// Repetitions per fleet size (the median is reported).
        #[arg(long, default_value_t = 7)]
        reps: usize,
        /// Fleet sizes.
        #[arg(long, value_delimiter = ',', default_value = "1,5,10,50,100")]
        n: Vec<usize>,
        /// Simulated seconds per run.
        #[arg(long, default_value_t = 20.0)]
        duration: f64,
    },
    /// Block ping-pong between two processes: typed ports, raw iceoryx2, Unix socket, UDP,
    /// pipe; busy-polling and blocking wake; one-way latency percentiles.
    Transport(transport::TransportArgs),
    /// The runtime's CycleTimer against cyclictest: release jitter, alternating halves.
    Timer(timer::TimerArgs),
    /// The paper's process graph (`flotilla launch`) against cyclictest, interleaved: per-task
    /// jitter, runtime overhead, sensor-to-actuator latency, deadline misses.
    Graph(graph::GraphArgs),
    /// The sensor-to-actuator path per schedule (timer phases as shipped and tightened,
    /// event-chained on one cpu and spread), alternated rounds, beside a same-core futex
    /// wake ring: latency, misses, and the control against in-process.
    Chain(chain::ChainArgs),
    /// Lockstep (`flotilla launch --mode lockstep`) against in-process steps per second, and
    /// the per-step cost split.
    Throughput(throughput::ThroughputArgs),
    /// The real-time graph for growing fleets: CPU, jitter, misses, latency; table and PNG.
    Scale(scale::ScaleArgs),
    /// Summed PSS of the real-time graph's processes, what it grows with (tasks, timing
    /// log, duration), against as many bare processes in the same run.
    Memory(memory::MemoryArgs),
    /// How long a stall of the machine the real-time loop rides out: SIGSTOP to the tasks
    /// of a scenario-4 launch for each stall length; worst lateness, barrier, fail-safe.
    Freeze(freeze::FreezeArgs),
    /// The bare cost of a lockstep step's wake-ups: P processes on one CPU wake each other in
    /// a ring (listener i -> notifier i+1), per wake-up kind; us per hop and per round.
    WakeRing(ring::RingArgs),
    /// A ring member of `wake-ring` (started by it; not for direct use).
    #[command(hide = true)]
    WakeRingPeer(ring::RingPeerArgs),
    /// Block one-way latency over Zenoh between two network namespaces against raw UDP
    /// between the same two, in alternating rounds of one run (root needed).
    Zenoh(zenoh::ZenohArgs),
    /// One side of `zenoh` (started by it in a namespace; not for direct use).
    #[command(hide = true)]
    ZenohPeer(zenoh::ZenohPeerArgs),
    /// One process of the graph benchmark's floor (started by it; not for direct use).
    #[command(hide = true)]
    Sleeper(floor::SleeperArgs),
    /// The pong side of `transport` (started by it; not for direct use).
    #[command(hide = true)]
    TransportPeer(transport::PeerArgs),
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let out = match cli.cmd {
        Cmd::TransportPeer(a) => return transport::peer(a),
        Cmd::Sleeper(a) => return floor::sleeper(a),
        Cmd::ZenohPeer(a) => return zenoh::peer(a),
        Cmd::Zenoh(a) => zenoh::run(&a)?,
        Cmd::WakeRingPeer(a) => return ring::peer(a),
        Cmd::WakeRing(a) => ring::run(&a)?,
        Cmd::Transport(a) => transport::run(&a)?,
        Cmd::Timer(a) => timer::run(&a)?,
        Cmd::Graph(a) => graph::run(&a)?,
        Cmd::Chain(a) => chain::run(&a)?,
        Cmd::Throughput(a) => throughput::run(&a)?,
        Cmd::Scale(a) => scale::run(&a)?,
        Cmd::Memory(a) => memory::run(&a)?,
        Cmd::Freeze(a) => freeze::run(&a)?,
        Cmd::Inprocess { reps, n, duration } => {
            let cpu = flotilla_runtime::procfs::cpu_model().unwrap_or_default();
            println!("in-process executor, {duration} s simulated at h = 1 ms, median of {reps} runs, one thread, no output files; beside it the same tasks stepped by a hand-written loop (direct calls), without and with the determinism digest, the three alternated run by run");
            println!("cpu: {cpu}");
            println!(
                "{:>5} {:>10} {:>10} {:>12} {:>10} {:>10} {:>12} {:>10} {:>12}",
                "N",
                "wall ms",
                "min ms",
                "x real time",
                "ns/v-step",
                "direct ms",
                "+digest ms",
                "/ direct",
                "/ +digest"
            );
            let mut rows = Vec::new();
            for &k in &n {
                let mut c = Config::paper().with_fleet(k);
                // Phases that fit N vessels in a period (the configuration is validated
                // before it runs; in-process the phases change nothing).
                graphrun::fit_staggers(&mut c);
                c.duration = duration;
                let (mut walls, mut floor, mut floor_d) = (Vec::new(), Vec::new(), Vec::new());
                let (mut ratios, mut ratios_d) = (Vec::new(), Vec::new());
                for r in 0..reps {
                    // The three in a rotating order, so that none always runs first.
                    let (mut g, mut d, mut dd) = (None, None, None);
                    for j in 0..3 {
                        match (r + j) % 3 {
                            0 => g = Some(inprocess::run(&c, None)?),
                            1 => d = Some(direct::run(&c, false)?),
                            _ => dd = Some(direct::run(&c, true)?),
                        }
                    }
                    let (g, d, dd) = (g.expect("run"), d.expect("run"), dd.expect("run"));
                    if r == 0 {
                        let fleet = serde_json::to_value(&g.fleet)?;
                        if fleet != serde_json::to_value(&d.fleet)?
                            || fleet != serde_json::to_value(&dd.fleet)?
                        {
                            anyhow::bail!("N = {k}: the hand-written loop computed other fleet metrics than the executor, so it is no floor for it");
                        }
                        if dd.output_digest.as_deref() != Some(g.output_digest.as_str()) {
                            anyhow::bail!(
                                "N = {k}: the hand-written loop's digest {:?} is not the executor's {}, so it is no floor for it",
                                dd.output_digest,
                                g.output_digest
                            );
                        }
                    }
                    walls.push(g.wall_s);
                    floor.push(d.wall_s);
                    floor_d.push(dd.wall_s);
                    ratios.push(g.wall_s / d.wall_s);
                    ratios_d.push(g.wall_s / dd.wall_s);
                }
                let min = walls.iter().copied().fold(f64::INFINITY, f64::min);
                let med = median(walls);
                let direct_med = median(floor);
                let direct_d_med = median(floor_d);
                let ratio = median(ratios);
                let ratio_d = median(ratios_d);
                let per = med * 1e9 / (c.steps() as f64 * k as f64);
                println!(
                    "{:>5} {:>10.2} {:>10.2} {:>12.0} {:>10.0} {:>10.2} {:>12.2} {:>10.3} {:>12.3}",
                    k,
                    med * 1e3,
                    min * 1e3,
                    duration / med,
                    per,
                    direct_med * 1e3,
                    direct_d_med * 1e3,
                    ratio,
                    ratio_d
                );
                rows.push(json!({"n": k, "wall_ms_median": med * 1e3, "wall_ms_min": min * 1e3, "realtime_factor": duration / med, "ns_per_vessel_step": per, "direct_ms_median": direct_med * 1e3, "direct_digest_ms_median": direct_d_med * 1e3, "generic_over_direct_median": ratio, "generic_over_direct_digest_median": ratio_d}));
            }
            json!({"bench": "inprocess", "duration_s": duration, "reps": reps, "cpu": cpu, "rows": rows})
        }
    };
    if let Some(p) = cli.json {
        std::fs::write(&p, serde_json::to_string_pretty(&out)? + "\n")?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
