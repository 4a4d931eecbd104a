//! `flotilla-bench transport`: one-way latency of a fixed-size block ping-pong between two
//! processes over five transports, two wake modes and several payload sizes.
//!
//! The bench process is the ping side; it re-executes itself as the pong side (the hidden
//! `transport-peer` subcommand). Both sides open every endpoint once, then the ping side
//! runs short batches of round trips, combination after combination in a freshly shuffled
//! order each round, so that whatever noise the machine makes hits every combination alike.
//! A batch is started and acknowledged over the peer's stdin/stdout; between batches both
//! processes sleep in a blocking read, which gives the kernel's own threads the cpus back.
//!
//! Transports: (a) `typed`: this project's `Publisher`/`Subscriber` (+ `Notifier`/`Listener`
//! for the blocking mode); (b) `raw`: iceoryx2 publish-subscribe and event services used
//! directly with the same service settings; (c) `uds`: a `SOCK_SEQPACKET` Unix socket pair;
//! (d) `udp`: two connected UDP sockets on 127.0.0.1; (e) `pipe`: a pair of pipes.
//! Modes: `busy` (try-receive in a loop) and `blocking` (listener wait / blocking read).
//! One-way latency is half the round trip.
//!
//! This file holds the command line (`TransportArgs`, the peer's `PeerArgs`), the
//! combinations measured and the constants both sides share; each mechanism's endpoint,
//! the two processes and the report are in the submodules.

mod endpoint;
mod fds;
mod guards;
mod peer;
mod ping;
mod pipe;
mod raw;
mod report;
mod side;
mod sock;
mod typed;

use std::os::fd::RawFd;
use std::time::Duration;

use clap::{Args, ValueEnum};

/// Tag of the iceoryx2 runs of this benchmark (for `cleanup_stale`).
const RUN_TAG: &str = "bench";
/// A batch that takes longer than this is a failure (peer dead or wedged).
const BATCH_TIMEOUT_NS: u64 = 10_000_000_000;
/// Without progress for this long the watchdog kills the peer and ends the bench.
const STALL_LIMIT: Duration = Duration::from_secs(20);
/// Timeout of one listener wait (the wait is repeated until the batch deadline).
const LISTENER_WAIT: Duration = Duration::from_millis(100);
/// Payload sizes with an iceoryx2 block type (16-byte header + filler).
const SIZES: [usize; 4] = [64, 256, 1024, 4096];

/// Transports compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum Kind {
    /// (a) flotilla-runtime typed ports.
    Typed,
    /// (b) iceoryx2 used directly.
    Raw,
    /// (c) Unix domain socket, SOCK_SEQPACKET.
    Uds,
    /// (d) UDP on loopback.
    Udp,
    /// (e) a pipe each way.
    Pipe,
}

impl Kind {
    fn name(self) -> &'static str {
        match self {
            Kind::Typed => "typed",
            Kind::Raw => "raw-iox2",
            Kind::Uds => "uds",
            Kind::Udp => "udp",
            Kind::Pipe => "pipe",
        }
    }
    fn arg(self) -> &'static str {
        match self {
            Kind::Typed => "typed",
            Kind::Raw => "raw",
            Kind::Uds => "uds",
            Kind::Udp => "udp",
            Kind::Pipe => "pipe",
        }
    }
}

/// How the receiver waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
pub enum Mode {
    /// Try-receive in a loop.
    Busy,
    /// Sleep until woken (listener wait / blocking read).
    Blocking,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Busy => "busy",
            Mode::Blocking => "blocking",
        }
    }
}

/// Options of `flotilla-bench transport`.
#[derive(Debug, Clone, Args)]
pub struct TransportArgs {
    /// Recorded round trips per combination (transport x payload x mode).
    #[arg(long, default_value_t = 5000)]
    pub round_trips: usize,
    /// Recorded round trips per batch (combinations alternate batch by batch).
    #[arg(long, default_value_t = 100)]
    pub batch: usize,
    /// Unrecorded round trips at the start of every batch.
    #[arg(long, default_value_t = 5)]
    pub warmup: usize,
    /// Payload sizes in bytes (64, 256, 1024, 4096).
    #[arg(long, value_delimiter = ',', default_value = "64,256,4096")]
    pub payloads: Vec<usize>,
    /// Transports.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "typed,raw,uds,udp,pipe"
    )]
    pub transports: Vec<Kind>,
    /// Wake modes.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "busy,blocking"
    )]
    pub modes: Vec<Mode>,
    /// CPU of the ping (this) process.
    #[arg(long, default_value_t = 0)]
    pub ping_cpu: usize,
    /// CPU of the pong (peer) process.
    #[arg(long, default_value_t = 1)]
    pub pong_cpu: usize,
    /// SCHED_FIFO priority of both processes (0: stay SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// Seed of the per-round shuffle of the combinations.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Options of the hidden peer subcommand (handed over by the ping side).
#[derive(Debug, Clone, Args)]
pub struct PeerArgs {
    #[arg(long)]
    prefix: String,
    #[arg(long)]
    root: String,
    /// uds,udp,pipe-read,pipe-write descriptors inherited from the ping side.
    #[arg(long, value_delimiter = ',')]
    fds: Vec<RawFd>,
    #[arg(long)]
    cpu: usize,
    #[arg(long)]
    priority: i32,
    #[arg(long, value_delimiter = ',')]
    payloads: Vec<usize>,
    #[arg(long, value_enum, value_delimiter = ',')]
    transports: Vec<Kind>,
    #[arg(long, value_enum, value_delimiter = ',')]
    modes: Vec<Mode>,
    #[arg(long)]
    parent_pid: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Combo {
    kind: Kind,
    size: usize,
    mode: Mode,
}

/// Every combination, in an order both processes compute alike.
fn combos(kinds: &[Kind], sizes: &[usize], modes: &[Mode]) -> Vec<Combo> {
    let mut kinds = kinds.to_vec();
    kinds.sort();
    kinds.dedup();
    let mut sizes = sizes.to_vec();
    sizes.sort();
    sizes.dedup();
    let mut modes = modes.to_vec();
    modes.sort();
    modes.dedup();
    let mut out = Vec::new();
    for &size in &sizes {
        for &mode in &modes {
            for &kind in &kinds {
                out.push(Combo { kind, size, mode });
            }
        }
    }
    out
}

pub use peer::peer;
pub use ping::run;

#[cfg(test)]
mod tests {
    use super::*;
    use flotilla_runtime::transport::Probe;

    #[test]
    fn combos_are_ordered_and_deduplicated() {
        let c = combos(
            &[Kind::Uds, Kind::Typed, Kind::Uds],
            &[256, 64],
            &[Mode::Blocking, Mode::Busy],
        );
        assert_eq!(c.len(), 8);
        assert_eq!(
            c[0],
            Combo {
                kind: Kind::Typed,
                size: 64,
                mode: Mode::Busy
            }
        );
        assert_eq!(c[7].size, 256);
        assert_eq!(c[7].mode, Mode::Blocking);
        assert_eq!(c[7].kind, Kind::Uds);
    }

    #[test]
    fn probe_sizes_match_payloads() {
        assert_eq!(core::mem::size_of::<Probe<{ 64 - 16 }>>(), 64);
        assert_eq!(core::mem::size_of::<Probe<{ 256 - 16 }>>(), 256);
        assert_eq!(core::mem::size_of::<Probe<{ 1024 - 16 }>>(), 1024);
        assert_eq!(core::mem::size_of::<Probe<{ 4096 - 16 }>>(), 4096);
    }
}
