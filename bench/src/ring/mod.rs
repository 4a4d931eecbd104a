//! `flotilla-bench wake-ring`: the bare cost of the wake-ups of a lockstep step.
//!
//! The lockstep executor runs its processes on one CPU and hands each step on through a
//! chain of blocking wake-ups. This benchmark keeps only that chain: P processes pinned to
//! one CPU (SCHED_FIFO where permitted) form a ring; member i sleeps on its own wake-up
//! `ring<s>/i` (a [`Listener`](flotilla_runtime::Listener) of this project's transport) and, when woken, notifies
//! `ring<s>/(i+1) mod P` (a [`Notifier`](flotilla_runtime::Notifier)); no data is moved and nothing is computed (unless
//! `--touch` asks for a per-hop cache footprint). One round, P hops, is what one lockstep step
//! of P processes spends on waking each other.
//!
//! The bench process is ring member 0 and the coordinator; members 1..P are copies of the
//! bench binary (the hidden `wake-ring-peer` subcommand) started through the runtime's
//! [`Supervisor`](flotilla_runtime::Supervisor). Each peer reads control lines from a pipe inherited as `--ctl-fd` and
//! answers on its stdout. For every segment (one wake-up kind, one repetition):
//!
//! 1. `L <kind> <segment>`: every member opens a [`Transport`](flotilla_runtime::Transport) of that kind and its
//!    listener, and answers `LISTENING`;
//! 2. `C`: every member opens its notifier to the next member (whose listener exists by
//!    now), and answers `READY`;
//! 3. `G`: every member enters the ring; member 0 starts round 0 with the first notify, so
//!    every member is listening before any notification is sent and none is lost. After its
//!    last round a peer closes its ports and answers `DONE`.
//!
//! Kinds alternate segment by segment (the order rotated each repetition) so that machine
//! noise hits all of them alike, and only the measured kind's ports exist during a segment.
//! Every listener wait has a timeout; a member without a wake-up for [`RING_STALL_NS`] ends
//! the run with an error, and a watchdog thread kills every peer when one dies or the run
//! makes no progress for [`STALL_LIMIT`]. Whatever happens, the peers are killed and
//! reaped and the run's iceoryx2 and futex files removed.
//!
//! This file holds the command line (`RingArgs`, the peer's `RingPeerArgs`), the wake-up
//! kinds, the limits and the entry point `run`; a member's ports, the peer process, the
//! bench's side of the control channel, the guards, the timed session and the report are
//! in the submodules.

mod guards;
mod peer;
mod peer_ctl;
mod ports;
mod report;
mod session;
mod touch;

use std::os::fd::RawFd;
use std::time::Duration;

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use flotilla_runtime::transport::Wake;
use flotilla_runtime::{cleanup_stale, ChildSpec, RunId, SpawnOptions, Supervisor};
use serde::Serialize;
use serde_json::Value;

use crate::conditions::Machine;

use guards::RunGuard;
use session::session;

/// Tag of the iceoryx2 runs of this benchmark (for `cleanup_stale`).
const RUN_TAG: &str = "ring";
/// Timeout of one listener wait (repeated until [`RING_STALL_NS`]).
const LISTENER_WAIT: Duration = Duration::from_millis(100);
/// A ring member without a wake-up for this long ends the run with an error.
pub const RING_STALL_NS: u64 = 5_000_000_000;
/// Without progress for this long the watchdog kills every peer.
pub const STALL_LIMIT: Duration = Duration::from_secs(20);
/// After the watchdog killed the peers, how long it waits for the bench to end by itself
/// before it removes the run's files and exits.
const WATCHDOG_GRACE: Duration = Duration::from_secs(10);
/// Most ring members (iceoryx2 services are opened for up to 136 nodes).
pub const MAX_PROCS: usize = 64;
/// Largest `--touch` buffer.
pub const MAX_TOUCH: usize = 256 << 20;
/// Cache line size assumed by `--touch`.
const LINE: usize = 64;

/// A wake-up kind as named on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum WakeKind {
    /// Futex words in shared memory ([`Wake::Futex`]).
    Futex,
    /// iceoryx2 semaphore events ([`Wake::Semaphore`]).
    Semaphore,
    /// iceoryx2 unix-datagram events ([`Wake::Iceoryx2`]).
    Iceoryx2,
}

impl WakeKind {
    /// The name used on the command line, in tables and in JSON.
    pub fn name(self) -> &'static str {
        match self {
            WakeKind::Futex => "futex",
            WakeKind::Semaphore => "semaphore",
            WakeKind::Iceoryx2 => "iceoryx2",
        }
    }

    /// The transport's wake-up kind.
    pub fn wake(self) -> Wake {
        match self {
            WakeKind::Futex => Wake::Futex,
            WakeKind::Semaphore => Wake::Semaphore,
            WakeKind::Iceoryx2 => Wake::Iceoryx2,
        }
    }

    fn parse(s: &str) -> Result<WakeKind> {
        <WakeKind as ValueEnum>::from_str(s, false).map_err(|_| {
            anyhow::anyhow!("unknown wake-up kind {s:?} (allowed: futex, semaphore, iceoryx2)")
        })
    }
}

/// Options of `flotilla-bench wake-ring`.
#[derive(Debug, Clone, Args)]
pub struct RingArgs {
    /// Ring members (processes), the bench process included; 12 is a lockstep step of the
    /// paper's graph.
    #[arg(long, default_value_t = 12)]
    pub procs: usize,
    /// Timed rounds per segment (one kind, one repetition); a round is `--procs` hops.
    #[arg(long, default_value_t = 20_000)]
    pub rounds: usize,
    /// Untimed rounds at the start of every segment.
    #[arg(long, default_value_t = 100)]
    pub warmup: usize,
    /// Repetitions; the kinds alternate within each.
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Wake-up kinds.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "futex,semaphore,iceoryx2"
    )]
    pub wake: Vec<WakeKind>,
    /// CPU of every ring member.
    #[arg(long, default_value_t = 0)]
    pub cpu: usize,
    /// SCHED_FIFO priority of every ring member (0: stay SCHED_OTHER).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// Bytes of a private buffer each member writes per hop, one byte per 64-byte line (0:
    /// none).
    #[arg(long, default_value_t = 0)]
    pub touch: usize,
}

/// Options of the hidden peer subcommand (handed over by the bench process).
#[derive(Debug, Clone, Args)]
pub struct RingPeerArgs {
    /// iceoryx2 prefix of the run.
    #[arg(long)]
    prefix: String,
    /// iceoryx2 root folder of the run.
    #[arg(long)]
    root: String,
    /// This member's index (1..procs).
    #[arg(long)]
    index: usize,
    /// Ring members.
    #[arg(long)]
    procs: usize,
    /// CPU to pin to.
    #[arg(long)]
    cpu: usize,
    /// SCHED_FIFO priority (0: none).
    #[arg(long)]
    priority: i32,
    /// Per-hop buffer bytes.
    #[arg(long)]
    touch: usize,
    /// Timed rounds per segment.
    #[arg(long)]
    rounds: usize,
    /// Untimed rounds per segment.
    #[arg(long)]
    warmup: usize,
    /// Read end of the control pipe.
    #[arg(long)]
    ctl_fd: RawFd,
}

fn check_args(a: &RingArgs) -> Result<()> {
    if !(2..=MAX_PROCS).contains(&a.procs) {
        bail!("--procs {}: a ring needs 2 to {MAX_PROCS} members", a.procs);
    }
    if a.rounds == 0 {
        bail!("--rounds 0: at least 1 timed round is needed");
    }
    if a.reps == 0 {
        bail!("--reps 0: at least 1 repetition is needed");
    }
    if a.wake.is_empty() {
        bail!("--wake: give at least one kind (allowed: futex, semaphore, iceoryx2)");
    }
    if !(0..=99).contains(&a.priority) {
        bail!(
            "--priority {}: allowed are 1..=99 (SCHED_FIFO) or 0 (SCHED_OTHER)",
            a.priority
        );
    }
    let cpus = flotilla_runtime::rt::cpu_count();
    if a.cpu >= cpus {
        bail!(
            "--cpu {}: this machine has {cpus} online cpus (allowed: 0..={})",
            a.cpu,
            cpus - 1
        );
    }
    if a.touch > MAX_TOUCH {
        bail!(
            "--touch {}: at most {MAX_TOUCH} bytes (256 MiB) are allowed",
            a.touch
        );
    }
    if a.rounds.checked_add(a.warmup).is_none() {
        bail!("--rounds {} + --warmup {} overflow", a.rounds, a.warmup);
    }
    Ok(())
}

/// The service name of member `i`'s wake-up in segment `seg`.
fn wake_name(seg: usize, i: usize) -> String {
    format!("ring{seg}/{i}")
}

/// Runs `flotilla-bench wake-ring`; prints the table and returns the JSON document.
pub fn run(a: &RingArgs) -> Result<Value> {
    check_args(a)?;
    let mut kinds = a.wake.clone();
    let mut seen = Vec::new();
    kinds.retain(|k| {
        let new = !seen.contains(k);
        seen.push(*k);
        new
    });
    let machine = Machine::read();
    let stale = cleanup_stale(RUN_TAG);
    // Declared first: dropped last, after the peers are reaped and every port is closed.
    let guard = RunGuard(RunId::new_unique(RUN_TAG));
    let run_id = guard.0.clone();
    let options = SpawnOptions {
        capture_stdout: true,
        ..SpawnOptions::default()
    };
    let mut sup = Supervisor::spawn_with(Vec::<ChildSpec>::new(), &options)?;
    match session(a, &kinds, &run_id, &mut sup, &options, machine, stale.len()) {
        Ok(v) => Ok(v),
        Err(e) => {
            let ends = sup.terminate_all(Duration::from_millis(500));
            run_id.cleanup();
            let left = run_id.leftovers();
            let ends: Vec<String> = ends.iter().map(|e| format!("{e:?}")).collect();
            Err(e.context(format!(
                "wake-ring failed; ring members ended: [{}]; iceoryx2 files left after cleanup: {}",
                ends.join(", "),
                if left.is_empty() {
                    "none".to_string()
                } else {
                    format!("{left:?}")
                }
            )))
        }
    }
}

pub use peer::peer;

#[cfg(test)]
mod tests {
    use super::*;

    fn args() -> RingArgs {
        RingArgs {
            procs: 12,
            rounds: 10,
            warmup: 0,
            reps: 1,
            wake: vec![WakeKind::Futex],
            cpu: 0,
            priority: 80,
            touch: 0,
        }
    }

    #[test]
    fn bad_options_are_named() {
        let mut a = args();
        a.procs = 1;
        assert!(check_args(&a)
            .unwrap_err()
            .to_string()
            .contains("--procs 1"));
        let mut a = args();
        a.cpu = 100_000;
        assert!(check_args(&a)
            .unwrap_err()
            .to_string()
            .contains("--cpu 100000"));
        let mut a = args();
        a.priority = 120;
        assert!(check_args(&a)
            .unwrap_err()
            .to_string()
            .contains("--priority"));
        let mut a = args();
        a.touch = MAX_TOUCH + 1;
        assert!(check_args(&a).unwrap_err().to_string().contains("--touch"));
        assert!(check_args(&args()).is_ok());
    }

    #[test]
    fn kinds_parse_by_name() {
        for k in [WakeKind::Futex, WakeKind::Semaphore, WakeKind::Iceoryx2] {
            assert_eq!(WakeKind::parse(k.name()).unwrap(), k);
        }
        assert!(WakeKind::parse("eventfd").is_err());
    }
}
