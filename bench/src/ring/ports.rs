//! One ring member's ports for one segment: its listener, the notifier to the next member,
//! and the timed-out wait for a wake-up.

use anyhow::{bail, Context, Result};
use flotilla_runtime::{now_ns, Listener, Notifier, RunId, Transport, TransportOptions};

use super::{wake_name, WakeKind, LISTENER_WAIT, RING_STALL_NS};

/// The ports of one member for one segment. Field order is drop order: ports before the
/// node they were made from.
pub(super) struct Ports {
    notifier: Option<Notifier>,
    listener: Listener,
    next: String,
    _transport: Transport,
}

impl Ports {
    /// Opens the transport of `kind` and this member's listener.
    pub(super) fn listen(
        run: &RunId,
        kind: WakeKind,
        seg: usize,
        index: usize,
        procs: usize,
    ) -> Result<Ports> {
        let options = TransportOptions {
            wake: kind.wake(),
            ..TransportOptions::default()
        };
        let transport = Transport::open_with(run, &format!("ring{index}"), options)
            .with_context(|| format!("opening the {} transport", kind.name()))?;
        let own = wake_name(seg, index);
        let listener = transport
            .listener(&own)
            .with_context(|| format!("opening listener {own}"))?;
        Ok(Ports {
            notifier: None,
            listener,
            next: wake_name(seg, (index + 1) % procs),
            _transport: transport,
        })
    }

    /// Opens the notifier of the next member's wake-up (whose listener exists by now).
    pub(super) fn connect(&mut self) -> Result<()> {
        let n = self
            ._transport
            .notifier(&self.next)
            .with_context(|| format!("opening notifier {}", self.next))?;
        self.notifier = Some(n);
        Ok(())
    }

    /// Sleeps until woken; an error after [`RING_STALL_NS`] without a wake-up, or at the
    /// first timeout after `abort` gives a reason.
    #[inline]
    pub(super) fn wait(&self, round: usize, abort: &impl Fn() -> Option<String>) -> Result<()> {
        let mut since: Option<u64> = None;
        loop {
            if self.listener.wait(LISTENER_WAIT)? {
                return Ok(());
            }
            // A timeout (or a signal): only now is the clock read.
            if let Some(why) = abort() {
                bail!("round {round} on {}: {why}", self.listener.name());
            }
            let now = now_ns();
            let start = *since.get_or_insert(now);
            if now - start >= RING_STALL_NS {
                bail!(
                    "no wake-up on {} for {} s in round {round}: a ring member is dead or stuck",
                    self.listener.name(),
                    RING_STALL_NS / 1_000_000_000
                );
            }
        }
    }

    /// Wakes the next member.
    #[inline]
    pub(super) fn notify(&self) -> Result<()> {
        let n = self.notifier.as_ref().context("notifier not connected")?;
        if n.notify()? == 0 {
            bail!("no listener on {}: the next ring member is gone", n.name());
        }
        Ok(())
    }
}
