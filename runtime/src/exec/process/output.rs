//! A process's output: the topic and its drain rings ([`Out`]), stamping and publishing a
//! computed block ([`stamp_and_publish`]), and the status block ([`Status`]).

use crate::block::{Message, StatusBlock, FLAG_VALID};
use crate::clock::now_ns;
use crate::metrics::TaskMetrics;
use crate::transport::{Publisher, TransportError};

use super::ProcessEnv;

/// A task's output: its topic, and one ring per drain task that reads it.
pub(super) struct Out<O: Message> {
    pub(super) main: Publisher<O>,
    pub(super) rings: Vec<Publisher<O>>,
}

impl<O: Message> Out<O> {
    /// Publishes a computed sample on the topic and into every ring.
    #[inline]
    pub(super) fn send(&mut self, b: &O) -> Result<(), TransportError> {
        match b.used_prefix() {
            // Only the bytes in use (a fleet block's vessels), into the topic and rings.
            Some(used) => {
                self.main.publish_prefix(b, used)?;
                for r in &mut self.rings {
                    r.publish_prefix(b, used)?;
                }
            }
            None => {
                self.main.publish(b)?;
                for r in &mut self.rings {
                    r.publish(b)?;
                }
            }
        }
        Ok(())
    }
}

/// Publishes the task's status block every few cycles.
pub(super) struct Status {
    pub(super) port: Publisher<StatusBlock>,
    pub(super) every: u64,
    pub(super) first: bool,
    pub(super) gauge: f64,
}

impl Status {
    #[inline]
    pub(super) fn maybe(
        &mut self,
        k: u64,
        tick: u64,
        m: &TaskMetrics,
        gauge: f64,
    ) -> Result<(), TransportError> {
        self.gauge = self.gauge.max(gauge);
        if !k.is_multiple_of(self.every) && !self.first {
            return Ok(());
        }
        self.first = false;
        let (every, g) = (self.every, self.gauge);
        self.port.publish_with(|s| {
            s.header.seq = k / every;
            s.header.step = tick;
            s.header.publish_ns = now_ns();
            s.header.flags = FLAG_VALID;
            s.cycles = m.cycles;
            s.deadline_misses = m.deadline_misses;
            s.skipped = m.skipped;
            s.stale_inputs = m.stale_inputs;
            s.gauge = g;
        })
    }
}

/// Stamps the private output block, digests it and publishes a copy; returns the
/// publication time.
#[inline]
pub(super) fn stamp_and_publish<O: Message>(
    env: &mut ProcessEnv<'_>,
    me: usize,
    tick: u64,
    sample_ns: u64,
    block: &mut O,
    out: &mut Out<O>,
) -> Result<u64, TransportError> {
    let h = block.header_mut();
    h.seq = env.out.published;
    h.step = tick;
    h.source = me as u32;
    h.sample_ns = sample_ns;
    block.digest(&mut env.out.digest);
    let t = now_ns();
    block.header_mut().publish_ns = t;
    out.send(block)?;
    env.out.published += 1;
    env.out.latency.record_between(sample_ns, t);
    Ok(t)
}
