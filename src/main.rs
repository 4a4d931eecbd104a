//! `flotilla`: formation control of autonomous surface vessels as a real-time process
//! graph over iceoryx2 shared memory. See README.md.

use flotilla::sim;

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
}

fn main() {
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Sim { o, compare } => {
            if compare {
                sim::compare(&o)
            } else {
                sim::sim(&o)
            }
        }
    };
    if let Err(e) = r {
        eprintln!("flotilla: error: {e:#}");
        std::process::exit(2);
    }
}
