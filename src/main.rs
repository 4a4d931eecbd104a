//! `flotilla`: formation control of autonomous surface vessels as a real-time process
//! graph over iceoryx2 shared memory. See README.md.

use flotilla::launch::Mode;
use flotilla::launch::{self, Ending};
use flotilla::sim;
use flotilla_runtime::app::TaskArgs;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "flotilla",
    version,
    about = "Real-time multi-vessel formation control (in-process, lockstep and real-time executors)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the configuration in-process (the oracle) and write trajectory.csv and summary.json.
    Sim {
        #[command(flatten)]
        o: sim::Overrides,
        /// Run the four scenarios without and with the eq 73 disturbance (Tables I and II).
        #[arg(long)]
        compare: bool,
    },
    /// Launch the process graph (2N + 3 processes over iceoryx2) and print the report.
    Launch {
        #[command(flatten)]
        o: sim::Overrides,
        /// realtime: wall clock and fixed cycles; lockstep: logical time, as fast as possible.
        #[arg(long, value_enum, default_value = "realtime")]
        mode: Mode,
        /// Run the graph over the hosts of this file (TOML `[[hosts]]`, docs/multi-host.md),
        /// each in its own network namespace, the edges between hosts over Zenoh.
        #[arg(long, value_name = "FILE")]
        hosts: Option<std::path::PathBuf>,
        /// Real time: take each task's CPU per cycle for the placement and the
        /// schedulability check from this earlier run's report.json (`loop_cpu_ns /
        /// cycles`) instead of the calibration before start.
        #[arg(long, value_name = "FILE")]
        wcet_from: Option<std::path::PathBuf>,
    },
    /// The real-time graph for a long run, checking processes, memory, descriptors, lost
    /// samples, the barrier constraint and the miss rate; exit 1 when a check fails.
    Soak {
        #[command(flatten)]
        o: sim::Overrides,
        #[command(flatten)]
        soak: launch::SoakOptions,
    },
    /// How much timing trouble the loop takes: dropped commands, delays and stalls, swept
    /// in-process with a simulated timing model (table, sweep.json, sweep.png).
    Sweep(flotilla::sweep::SweepArgs),
    /// Re-run a real-time run's recorded timing in-process (every task step on the inputs
    /// it used) and compare the trajectory with the recorded one; exit 1 when it differs.
    Replay(flotilla::replay::ReplayArgs),
    /// Convert an existing run folder (trajectory.csv, report.json, timing logs) to
    /// record.mcap, also one made before MCAP recording.
    Export(flotilla::export::ExportArgs),
    /// List the recorded runs (default folder runs/), newest first: kind, start, outcome
    /// and headline figures (miss rate, worst true |z|/bound, IAE).
    Runs(flotilla::runs::RunsArgs),
    /// Check what decides real-time behaviour on this machine (kernel, limits, cpus,
    /// clocks) and say what to change; `launch` records the same checks in its report.
    Doctor(flotilla_runtime::doctor::DoctorArgs),
    /// One process of the graph (started by `launch`).
    #[command(hide = true)]
    Task(TaskArgs),
    /// One host's share of a multi-host run (started by `launch --hosts`).
    #[command(hide = true)]
    Node(flotilla_runtime::hosts::node::NodeArgs),
}

fn main() {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Sim { o, compare } => {
            if compare {
                // The comparison breaks the barrier on purpose (scenarios without it).
                sim::compare(&o)
            } else {
                match sim::sim(&o) {
                    Ok(e @ (Ending::ConstraintViolated | Ending::NumericFault)) => {
                        eprintln!("flotilla: sim: outcome {e} (see summary.json)");
                        std::process::exit(1);
                    }
                    Ok(_) => Ok(()),
                    Err(e) => Err(e),
                }
            }
        }
        Cmd::Launch {
            o,
            mode,
            hosts: Some(file),
            ..
        } => match launch::launch_hosts(&o, mode, &file) {
            Ok(true) => Ok(()),
            Ok(false) => std::process::exit(1),
            Err(e) => Err(e),
        },
        Cmd::Node(a) => match launch::node(&a) {
            Ok(true) => Ok(()),
            Ok(false) => std::process::exit(1),
            Err(e) => Err(e),
        },
        Cmd::Launch {
            o,
            mode,
            hosts: None,
            wcet_from,
        } => match launch::launch(&o, mode, wcet_from.as_deref()) {
            Ok(Ending::Completed) => Ok(()),
            Ok(Ending::Interrupted) => std::process::exit(130),
            Ok(Ending::Failed(e)) => Err(anyhow::anyhow!("{e} (the report was written)")),
            Ok(e @ (Ending::ConstraintViolated | Ending::NumericFault)) => {
                eprintln!("flotilla: launch: outcome {e} (see the report)");
                std::process::exit(1);
            }
            Err(e) => Err(e),
        },
        Cmd::Soak { o, soak } => match launch::launch_with(&o, Mode::Realtime, Some(&soak), None) {
            Ok((Ending::Interrupted, _)) => std::process::exit(130),
            Ok((e, _)) if e.is_verdict() => {
                eprintln!("flotilla: soak: outcome {e} (see the report)");
                std::process::exit(1);
            }
            Ok((_, true)) => Ok(()),
            Ok((_, false)) => {
                eprintln!("flotilla: soak: a check failed (see the report)");
                std::process::exit(1);
            }
            Err(e) => Err(e),
        },
        Cmd::Sweep(a) => flotilla::sweep::sweep(&a),
        Cmd::Export(a) => flotilla::export::export(&a),
        Cmd::Replay(a) => match flotilla::replay::replay(&a) {
            Ok(true) => Ok(()),
            Ok(false) => std::process::exit(1),
            Err(e) => Err(e),
        },
        Cmd::Runs(a) => flotilla::runs::runs(&a),
        Cmd::Doctor(a) => match flotilla_runtime::doctor::command(&a) {
            Ok(0) => Ok(()),
            Ok(code) => std::process::exit(code.into()),
            Err(e) => Err(anyhow::anyhow!(e)),
        },
        Cmd::Task(a) => {
            let stop = flotilla_runtime::install_stop_handler();
            flotilla_runtime::app::task_main::<flotilla::paper::Paper>(&a, stop)
                .map_err(anyhow::Error::from)
        }
    };
    if let Err(e) = r {
        eprintln!("flotilla: error: {}", one_line(&e));
        std::process::exit(2);
    }
}

/// The error and its causes on one line, `a: b: c`, leaving out a cause whose text the
/// message before it already ends with (typed errors that print their source, wrapped in
/// context, would otherwise say it twice).
fn one_line(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if out.ends_with(&c) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&c);
    }
    out
}
