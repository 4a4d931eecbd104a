//! Mechanism (b): iceoryx2 publish-subscribe and event services used directly, configured
//! exactly as the runtime configures its own, one per payload size.

use anyhow::{anyhow, bail, Result};
use flotilla_runtime::transport::Probe;
use flotilla_runtime::{now_ns, TransportOptions};
use iceoryx2::prelude::{ipc, Node, ServiceName};

use super::endpoint::{check_deadline, Batch, Endpoint};
use super::{LISTENER_WAIT, SIZES};

type RawPub<const N: usize> = iceoryx2::port::publisher::Publisher<ipc::Service, Probe<N>, ()>;
type RawSub<const N: usize> = iceoryx2::port::subscriber::Subscriber<ipc::Service, Probe<N>, ()>;
type RawNotifier = iceoryx2::port::notifier::Notifier<ipc::Service>;
type RawListener = iceoryx2::port::listener::Listener<ipc::Service>;

/// (b) iceoryx2 directly, with the services configured exactly as the runtime does.
struct RawEnd<const N: usize> {
    tx: RawPub<N>,
    rx: RawSub<N>,
    notifier: Option<RawNotifier>,
    listener: Option<RawListener>,
    block: Probe<N>,
    last: u64,
}

fn service_name(s: &str) -> Result<ServiceName> {
    ServiceName::new(s).map_err(|e| anyhow!("service name {s:?}: {e:?}"))
}

impl<const N: usize> RawEnd<N> {
    pub(super) fn open(
        node: &Node<ipc::Service>,
        base: &str,
        out: &str,
        inp: &str,
        blocking: bool,
    ) -> Result<Self> {
        let o = TransportOptions::default();
        let pubsub = |name: String| {
            node.service_builder(&service_name(&name)?)
                .publish_subscribe::<Probe<N>>()
                .enable_safe_overflow(true)
                .subscriber_max_buffer_size(1)
                .history_size(1)
                .subscriber_max_borrowed_samples(2)
                .max_publishers(o.max_publishers)
                .max_subscribers(o.max_subscribers)
                .max_nodes(o.max_nodes)
                .open_or_create()
                .map_err(|e| anyhow!("raw pub-sub {name}: {e:?}"))
        };
        let event = |name: String| {
            node.service_builder(&service_name(&name)?)
                .event()
                .max_notifiers(o.max_notifiers)
                .max_listeners(o.max_listeners)
                .max_nodes(o.max_nodes)
                .open_or_create()
                .map_err(|e| anyhow!("raw event {name}: {e:?}"))
        };
        let tx = pubsub(format!("{base}/{out}"))?
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| anyhow!("raw publisher: {e:?}"))?;
        let rx = pubsub(format!("{base}/{inp}"))?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("raw subscriber: {e:?}"))?;
        let (notifier, listener) = if blocking {
            let n = event(format!("{base}/{out}.wake"))?
                .notifier_builder()
                .create()
                .map_err(|e| anyhow!("raw notifier: {e:?}"))?;
            let l = event(format!("{base}/{inp}.wake"))?
                .listener_builder()
                .create()
                .map_err(|e| anyhow!("raw listener: {e:?}"))?;
            (Some(n), Some(l))
        } else {
            (None, None)
        };
        let block = Probe::<N> {
            fill: [0xa5; N],
            ..Probe::default()
        };
        Ok(RawEnd {
            tx,
            rx,
            notifier,
            listener,
            block,
            last: 0,
        })
    }

    #[inline]
    fn wait(&self, deadline_ns: u64) -> Result<()> {
        if let Some(l) = &self.listener {
            let n = l
                .timed_wait(|_| {}, LISTENER_WAIT)
                .map_err(|e| anyhow!("raw listener wait: {e:?}"))?;
            if n == 0 && now_ns() > deadline_ns {
                bail!("raw: no wake-up before the deadline");
            }
        }
        Ok(())
    }

    #[inline]
    fn notify(&self) -> Result<()> {
        if let Some(n) = &self.notifier {
            n.notify().map_err(|e| anyhow!("raw notify: {e:?}"))?;
        }
        Ok(())
    }
}

impl<const N: usize> Endpoint for RawEnd<N> {
    #[inline]
    fn send(&mut self, seq: u64) -> Result<()> {
        self.block.seq = seq;
        let sample = self.tx.loan_uninit()?.write_payload(self.block);
        sample.send()?;
        self.notify()
    }

    #[inline]
    fn recv(&mut self, expect: u64, deadline_ns: u64) -> Result<()> {
        let mut spins = 0u32;
        loop {
            self.wait(deadline_ns)?;
            let mut got = false;
            while let Some(s) = self.rx.receive()? {
                got |= s.payload().seq == expect;
            }
            if got {
                return Ok(());
            }
            check_deadline(&mut spins, deadline_ns, "raw")?;
        }
    }

    #[inline]
    fn echo(&mut self, deadline_ns: u64) -> Result<()> {
        let mut spins = 0u32;
        loop {
            self.wait(deadline_ns)?;
            let mut newest = None;
            while let Some(s) = self.rx.receive()? {
                newest = Some(s);
            }
            if let Some(s) = newest {
                if s.payload().seq > self.last {
                    self.last = s.payload().seq;
                    let out = self.tx.loan_uninit()?.write_payload(*s.payload());
                    out.send()?;
                    drop(s);
                    return self.notify();
                }
            }
            check_deadline(&mut spins, deadline_ns, "raw")?;
        }
    }
}

pub(super) fn raw_end(
    node: &Node<ipc::Service>,
    size: usize,
    base: &str,
    out: &str,
    inp: &str,
    blocking: bool,
) -> Result<Box<dyn Batch>> {
    Ok(match size {
        64 => Box::new(RawEnd::<{ 64 - 16 }>::open(node, base, out, inp, blocking)?),
        256 => Box::new(RawEnd::<{ 256 - 16 }>::open(
            node, base, out, inp, blocking,
        )?),
        1024 => Box::new(RawEnd::<{ 1024 - 16 }>::open(
            node, base, out, inp, blocking,
        )?),
        4096 => Box::new(RawEnd::<{ 4096 - 16 }>::open(
            node, base, out, inp, blocking,
        )?),
        s => bail!("payload {s} B not supported (use one of {SIZES:?})"),
    })
}
