//! Mechanism (a): the runtime's typed latest-value ports (`Publisher`/`Subscriber`, with
//! `Notifier`/`Listener` for the blocking mode), one per payload size.

use anyhow::{bail, Result};
use flotilla_runtime::transport::Probe;
use flotilla_runtime::{now_ns, Listener, Publisher, Subscriber, Transport};

use super::endpoint::{check_deadline, Batch, Endpoint};
use super::{LISTENER_WAIT, SIZES};

/// (a) The runtime's typed latest-value ports.
struct TypedEnd<const N: usize> {
    tx: Publisher<Probe<N>>,
    rx: Subscriber<Probe<N>>,
    wake: Option<Listener>,
    block: Probe<N>,
    last: u64,
}

impl<const N: usize> TypedEnd<N> {
    pub(super) fn open(
        t: &Transport,
        base: &str,
        out: &str,
        inp: &str,
        blocking: bool,
    ) -> Result<Self> {
        let mut tx = t.publisher::<Probe<N>>(&format!("{base}/{out}"))?;
        let rx = t.subscriber::<Probe<N>>(&format!("{base}/{inp}"))?;
        let wake = if blocking {
            tx.add_wake(t.notifier(&format!("{base}/{out}.wake"))?);
            Some(t.listener(&format!("{base}/{inp}.wake"))?)
        } else {
            None
        };
        let block = Probe::<N> {
            fill: [0xa5; N],
            ..Probe::default()
        };
        Ok(TypedEnd {
            tx,
            rx,
            wake,
            block,
            last: 0,
        })
    }

    /// Waits for a block newer than `after` (and, with `exact`, equal to it); returns its seq.
    #[inline]
    fn wait_for(&mut self, want: u64, exact: bool, deadline_ns: u64) -> Result<u64> {
        let mut spins = 0u32;
        loop {
            if let Some(l) = &self.wake {
                let woken = l.wait(LISTENER_WAIT)?;
                if !woken && now_ns() > deadline_ns {
                    bail!("typed: no wake-up before the deadline");
                }
            }
            let (v, fresh) = self.rx.latest_fresh()?;
            if fresh {
                let s = v.map_or(0, |p| p.seq);
                if (exact && s == want) || (!exact && s > want) {
                    return Ok(s);
                }
            }
            check_deadline(&mut spins, deadline_ns, "typed")?;
        }
    }
}

impl<const N: usize> Endpoint for TypedEnd<N> {
    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        self.block.seq = seq;
        self.tx.publish(&self.block)?;
        Ok(())
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        self.wait_for(expect, true, deadline_ns).map(|_| ())
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        self.last = self.wait_for(self.last, false, deadline_ns)?;
        let echoed = *self.rx.held().expect("a fresh sample is held");
        self.tx.publish(&echoed)?;
        Ok(())
    }
}

pub(super) fn typed_end(
    t: &Transport,
    size: usize,
    base: &str,
    out: &str,
    inp: &str,
    blocking: bool,
) -> Result<Box<dyn Batch>> {
    Ok(match size {
        64 => Box::new(TypedEnd::<{ 64 - 16 }>::open(t, base, out, inp, blocking)?),
        256 => Box::new(TypedEnd::<{ 256 - 16 }>::open(t, base, out, inp, blocking)?),
        1024 => Box::new(TypedEnd::<{ 1024 - 16 }>::open(
            t, base, out, inp, blocking,
        )?),
        4096 => Box::new(TypedEnd::<{ 4096 - 16 }>::open(
            t, base, out, inp, blocking,
        )?),
        s => bail!("payload {s} B not supported (use one of {SIZES:?})"),
    })
}
