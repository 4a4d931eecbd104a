//! What every measured mechanism implements (`Endpoint`) and the timed batch loop over it
//! (`Batch`): the ping side's round trips and the pong side's echoes, with their deadline.

use anyhow::{bail, Result};
use flotilla_runtime::{now_ns, LatencyRecorder};

use super::BATCH_TIMEOUT_NS;

/// One side of one combination. The ping side calls `send` then `recv`; the pong side calls
/// `echo`. `begin` runs once at the start of every batch.
pub(super) trait Endpoint {
    fn begin(&mut self) -> Result<()> {
        Ok(())
    }
    /// Sends the block carrying `seq`.
    fn send(&mut self, seq: u64) -> Result<()>;
    /// Waits for the block carrying `expect`.
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()>;
    /// Waits for a new block and sends its contents back.
    fn echo(&mut self, deadline_ns: u64) -> Result<()>;
}

/// A batch of round trips; implemented for every [`Endpoint`] so that the timed loop is
/// monomorphic (no dynamic call between the two clock reads).
pub(super) trait Batch {
    fn ping(
        &mut self,
        seq: &mut u64,
        n: usize,
        warmup: usize,
        rec: &mut LatencyRecorder,
    ) -> Result<()>;
    fn pong(&mut self, n: usize) -> Result<()>;
}

impl<E: Endpoint> Batch for E {
    fn ping(
        &mut self,
        seq: &mut u64,
        n: usize,
        warmup: usize,
        rec: &mut LatencyRecorder,
    ) -> Result<()> {
        self.begin()?;
        let deadline = now_ns() + BATCH_TIMEOUT_NS;
        for i in 0..warmup + n {
            *seq += 1;
            let t0 = now_ns();
            self.send(*seq)?;
            self.recv(*seq, deadline)?;
            let t1 = now_ns();
            if i >= warmup {
                rec.record(t1 - t0);
            }
        }
        Ok(())
    }

    fn pong(&mut self, n: usize) -> Result<()> {
        self.begin()?;
        let deadline = now_ns() + BATCH_TIMEOUT_NS;
        for _ in 0..n {
            self.echo(deadline)?;
        }
        Ok(())
    }
}

#[inline]
pub(super) fn check_deadline(spins: &mut u32, deadline_ns: u64, what: &str) -> Result<()> {
    *spins = spins.wrapping_add(1);
    if spins.is_multiple_of(1024) && now_ns() > deadline_ns {
        bail!(
            "{what}: no answer within {} s",
            BATCH_TIMEOUT_NS / 1_000_000_000
        );
    }
    Ok(())
}

pub(super) fn put_seq(buf: &mut [u8], seq: u64) {
    buf[..8].copy_from_slice(&seq.to_ne_bytes());
}

pub(super) fn get_seq(buf: &[u8]) -> u64 {
    u64::from_ne_bytes(buf[..8].try_into().expect("8 bytes"))
}
