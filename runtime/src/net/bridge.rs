//! The bridge of one host: forwards the blocks of the edges that cross hosts
//! ([`crate::graph::Graph::bridge_plan`]) between this host's iceoryx2 services and Zenoh,
//! in its own cycle, with its own metrics and the link faults of `[inject]`.
//!
//! The bridge thread sleeps until its next send cycle (every [`BridgeOptions::period_ns`],
//! absolute releases), until a block arrives over Zenoh (the arrival unparks it:
//! [`ZenohNet::receiver_waking`]), or until a held block falls due, and then does what is
//! due of:
//!
//! 1. **send** (at a send cycle): for each topic produced here and read elsewhere, every block its producer
//!    published since the previous cycle, taken from the ring the producer feeds the
//!    bridge through ([`crate::graph::Graph::bridge_ring_name`], 5 ms of its samples: a
//!    late cycle loses nothing, a bridge far behind sends fresh blocks), is sent over Zenoh as its bytes, oldest first (best effort: dropped,
//!    never queued, when the link is congested). A ring that overflowed (the bridge
//!    stalled) shows as gaps in the sequence numbers, counted `missed`; after the run the
//!    bridge sends what is left in the rings, so that `forwarded + missed` equals the
//!    producer's publications;
//! 2. **receive** (at every wake-up): for each topic read here and produced elsewhere, every block that
//!    arrived over Zenoh is taken, its sequence number checked (a gap counts the blocks
//!    that never came as `lost`), and the link faults applied ([`LinkFaults`]): lost, or
//!    held for the injected delay in a bounded queue of preallocated slots;
//! 3. **publish**: every held block that is due is published on this host's iceoryx2
//!    service of the topic, in arrival order, and its forward latency recorded: from the
//!    producer's `publish_ns` to this publication (CLOCK_MONOTONIC of two hosts: on one
//!    machine the same clock; between machines corrected by the measured offset
//!    [`BridgeOptions::clock_offset_ns`], and only as good as chrony or PTP make it).
//!
//! A block whose queue is full when it arrives is dropped and counted (`overflow`). The
//! loop allocates nothing itself after setup; Zenoh's own threads do (see `zenoh.rs`).

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use super::faults::{Fate, LinkState};
use super::{EdgeReceiver, EdgeSender, IceSender, LinkFaults, NetError, ZenohNet};
use crate::block::PortType;
use crate::clock::now_ns;
use crate::exec::ports::ErasedRing;
use crate::graph::{BridgePlan, Graph};
use crate::metrics::{LatencyRecorder, Percentiles};
use crate::transport::Transport;

/// How a bridge runs.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeOptions {
    /// This host.
    pub host: String,
    /// The bridge's cycle (ns).
    pub period_ns: u64,
    /// Blocks each received edge may hold (the injected delay's queue).
    pub depth: usize,
    /// Link faults (the first model that applies to a received topic on this host).
    pub faults: Vec<LinkFaults>,
    /// The other hosts' clock minus this host's (ns), subtracted from a received block's
    /// `publish_ns` for its latency; 0 on one machine.
    pub clock_offset_ns: i64,
    /// Stop after this time (CLOCK_MONOTONIC ns), if given.
    pub until_ns: Option<u64>,
}

impl Default for BridgeOptions {
    fn default() -> Self {
        BridgeOptions {
            host: crate::graph::LOCAL_HOST.into(),
            period_ns: 1_000_000,
            depth: 256,
            faults: Vec::new(),
            clock_offset_ns: 0,
            until_ns: None,
        }
    }
}

/// What a bridge did on one edge: a row of the report's `bridges[].edges`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EdgeReport {
    /// The topic.
    pub topic: String,
    /// `send` (iceoryx2 to Zenoh) or `receive` (Zenoh to iceoryx2).
    pub direction: String,
    /// The Zenoh key expression.
    pub key: String,
    /// Blocks forwarded (sent over Zenoh, or published on iceoryx2).
    pub forwarded: u64,
    /// Send: blocks the producer published that the bridge never saw (overwritten in its
    /// ring while the bridge stalled: gaps in the sequence numbers).
    pub missed: u64,
    /// Receive: blocks that arrived over Zenoh.
    pub arrived: u64,
    /// Receive: blocks that never arrived (gaps in the producer's sequence numbers).
    pub lost: u64,
    /// Receive: blocks the injected faults dropped (independent losses and bursts).
    pub injected_lost: u64,
    /// Receive: of those, in bursts.
    pub injected_burst_lost: u64,
    /// Receive: blocks dropped because the hold queue was full.
    pub overflow: u64,
    /// Receive: the most blocks held at once.
    pub queue_max: u64,
    /// Receive: forward latency (ns), producer's publication to this host's.
    pub latency: Percentiles,
    /// Receive: the age (ns) of the block's sample when published on this host: from its
    /// header's `sample_ns` (the oldest measurement of the chain behind it) to this
    /// host's publication. For a vessel's command at the sea: sensor to actuator.
    #[serde(default)]
    pub sample_age: Percentiles,
}

/// What a bridge did: `bridges[]` of the report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BridgeReport {
    /// Its host.
    pub host: String,
    /// Send cycles run (every [`BridgeOptions::period_ns`]).
    pub cycles: u64,
    /// Times the bridge woke: its send cycles, arrivals, held blocks falling due (several
    /// of them at once count once), and a look at the stop flag after 20 ms without any.
    #[serde(default)]
    pub wakes: u64,
    /// Cycles that began after the next one was due (the bridge fell behind).
    pub overruns: u64,
    /// The most Zenoh peers connected at once.
    pub peers_max: u64,
    /// One row per forwarded edge: sent ones first.
    pub edges: Vec<EdgeReport>,
    /// What the bridge thread and the Zenoh threads of its node obtained (SCHED_FIFO,
    /// cpu): [`super::bridge_rt`].
    #[serde(default)]
    pub rt: super::bridge_rt::BridgeRt,
}

struct SendEdge {
    port: PortType,
    last_seq: Option<u64>,
    from: Box<dyn ErasedRing>,
    to: super::ZenohSender,
    row: EdgeReport,
}

/// Opens the ring the producer of `plan.send[k]` feeds this bridge through.
pub(super) fn open_ring(
    tr: &Transport,
    plan: &BridgePlan,
    k: usize,
) -> Result<Box<dyn ErasedRing>, NetError> {
    let (topic, port) = &plan.send[k];
    let depth = plan.send_depth.get(k).copied().unwrap_or(4);
    Ok((port.open_ring)(
        tr,
        &Graph::bridge_ring_name(topic),
        depth,
    )?)
}

impl SendEdge {
    /// Sends every block that arrived in the ring since the last call, oldest first.
    fn send_new(&mut self) -> Result<(), NetError> {
        let (to, row, port, last) = (&mut self.to, &mut self.row, &self.port, &mut self.last_seq);
        let mut err = None;
        self.from.take_each_bytes(&mut |bytes| {
            if let Some(h) = port.header_in(bytes) {
                // Before the first one taken, every earlier block was missed too.
                row.missed += h.seq.saturating_sub(last.map_or(0, |l| l + 1));
                *last = Some(h.seq);
            }
            if err.is_none() {
                match to.send(bytes) {
                    Ok(()) => row.forwarded += 1,
                    Err(x) => err = Some(x),
                }
            }
        })?;
        err.map_or(Ok(()), Err)
    }
}

struct Held {
    due_ns: u64,
    publish_ns: u64,
    sample_ns: u64,
    bytes: Box<[u8]>,
}

struct ReceiveEdge {
    port: PortType,
    from: super::ZenohReceiver,
    to: IceSender,
    /// The chain word of a task here released by this topic's arrival
    /// ([`BridgePlan::chain`]), notified after each publication.
    chain: Option<crate::transport::Notifier>,
    faults: Option<LinkState>,
    last_seq: Option<u64>,
    /// A ring of preallocated slots: `head` is the oldest held, `len` are held.
    slots: Vec<Held>,
    head: usize,
    len: usize,
    latency: LatencyRecorder,
    sample_age: LatencyRecorder,
    row: EdgeReport,
}

impl ReceiveEdge {
    fn take_arrivals(&mut self, now: u64) -> Result<(), NetError> {
        loop {
            let (port, slots, head, len) = (&self.port, &mut self.slots, self.head, &mut self.len);
            let (faults, last_seq, row) = (&mut self.faults, &mut self.last_seq, &mut self.row);
            let got = self.from.recv(&mut |bytes| {
                row.arrived += 1;
                let Some(h) = port.header_in(bytes) else {
                    return;
                };
                match *last_seq {
                    Some(l) if h.seq > l => row.lost += h.seq - l - 1,
                    // A restarted producer counts from 0 again.
                    _ => {}
                }
                *last_seq = Some(h.seq);
                let hold = match faults.as_mut().map(LinkState::next) {
                    Some(Fate::Lost { burst }) => {
                        row.injected_lost += 1;
                        row.injected_burst_lost += u64::from(burst);
                        return;
                    }
                    Some(Fate::Hold(ns)) => ns,
                    None => 0,
                };
                if *len == slots.len() {
                    row.overflow += 1;
                    return;
                }
                let cap = slots.len();
                let s = &mut slots[(head + *len) % cap];
                s.bytes.copy_from_slice(bytes);
                // Never before an older block: order is kept.
                s.due_ns = now + hold;
                s.publish_ns = h.publish_ns;
                s.sample_ns = h.sample_ns;
                *len += 1;
                row.queue_max = row.queue_max.max(*len as u64);
            })?;
            if !got {
                return Ok(());
            }
        }
    }

    /// When the oldest held block is due (`None`: none held).
    fn next_due(&self) -> Option<u64> {
        (self.len > 0).then(|| self.slots[self.head].due_ns)
    }

    fn publish_due(&mut self, now: u64, offset_ns: i64) -> Result<(), NetError> {
        let mut last_due = 0;
        while self.len > 0 {
            let s = &self.slots[self.head];
            // Keep order: a block is due no earlier than the one before it.
            let due = s.due_ns.max(last_due);
            if due > now {
                break;
            }
            last_due = due;
            self.to.send(&s.bytes)?;
            if let Some(n) = &self.chain {
                n.notify()?;
            }
            let published = now_ns();
            let remote = s.publish_ns.saturating_add_signed(-offset_ns);
            self.latency.record_between(remote, published);
            if s.sample_ns != 0 {
                let sampled = s.sample_ns.saturating_add_signed(-offset_ns);
                self.sample_age.record_between(sampled, published);
            }
            self.row.forwarded += 1;
            self.head = (self.head + 1) % self.slots.len();
            self.len -= 1;
        }
        Ok(())
    }
}

/// The longest the bridge sleeps before it looks at its stop flag again (ns).
const STOP_CHECK_NS: u64 = 20_000_000;

/// Runs the bridge of `plan` on this host's iceoryx2 node `tr` and Zenoh session `net`
/// until `stop` is set (or [`BridgeOptions::until_ns`]); returns what it did.
pub fn run(
    plan: &BridgePlan,
    tr: &Transport,
    net: &ZenohNet,
    opts: &BridgeOptions,
    stop: &AtomicBool,
) -> Result<BridgeReport, NetError> {
    let mut sends = Vec::with_capacity(plan.send.len());
    for (k, (topic, port)) in plan.send.iter().enumerate() {
        let to = net.sender(topic, port)?;
        sends.push(SendEdge {
            port: *port,
            last_seq: None,
            from: open_ring(tr, plan, k)?,
            row: EdgeReport {
                topic: topic.clone(),
                direction: "send".into(),
                key: to.key().to_owned(),
                ..EdgeReport::default()
            },
            to,
        });
    }
    let mut receives = Vec::with_capacity(plan.receive.len());
    // Every arrival unparks this thread: a received block is published when it comes,
    // not at the next cycle.
    let me = std::thread::current();
    for (j, (topic, port)) in plan.receive.iter().enumerate() {
        let from = net.receiver_waking(topic, port, opts.depth, Some(me.clone()))?;
        let faults = opts
            .faults
            .iter()
            .find(|f| f.is_active() && f.applies_to(&opts.host, topic))
            .map(|f| LinkState::new(f, j as u64));
        receives.push(ReceiveEdge {
            port: *port,
            row: EdgeReport {
                topic: topic.clone(),
                direction: "receive".into(),
                key: from.key().to_owned(),
                ..EdgeReport::default()
            },
            from,
            to: IceSender::open(tr, topic, port)?,
            chain: match plan.chain.get(j).cloned().flatten() {
                Some(w) => Some(tr.notifier(&w)?),
                None => None,
            },
            faults,
            last_seq: None,
            slots: (0..opts.depth.max(1))
                .map(|_| Held {
                    due_ns: 0,
                    publish_ns: 0,
                    sample_ns: 0,
                    bytes: vec![0u8; port.size].into_boxed_slice(),
                })
                .collect(),
            head: 0,
            len: 0,
            latency: LatencyRecorder::new(),
            sample_age: LatencyRecorder::new(),
        });
    }
    let mut report = BridgeReport {
        host: opts.host.clone(),
        ..BridgeReport::default()
    };
    let period = opts.period_ns.max(1);
    let mut next = now_ns();
    let mut last_peer_check = 0u64;
    while !stop.load(Ordering::Relaxed) && opts.until_ns.is_none_or(|u| now_ns() < u) {
        let now = now_ns();
        report.wakes += 1;
        if now >= next {
            if now >= next + period {
                report.overruns += 1;
            }
            for e in &mut sends {
                e.send_new()?;
            }
            report.cycles += 1;
            next += period;
            if next + 100 * period < now {
                // Far behind (a stall): resume from now instead of running the missed cycles.
                next = now;
            }
        }
        for e in &mut receives {
            e.take_arrivals(now)?;
            e.publish_due(now, opts.clock_offset_ns)?;
        }
        // The peer count is a query of the session: once a second, off the per-cycle path.
        if now.saturating_sub(last_peer_check) > 1_000_000_000 {
            last_peer_check = now;
            report.peers_max = report.peers_max.max(net.peers() as u64);
        }
        // Asleep until the next send cycle, the next held block's due time (an injected
        // delay), or an arrival (which unparks this thread); at most STOP_CHECK_NS, so
        // that a stop is seen whatever the cycle.
        let after = now_ns();
        let wake_at = receives
            .iter()
            .filter_map(ReceiveEdge::next_due)
            .fold(next, u64::min)
            .min(after + STOP_CHECK_NS);
        if wake_at > after {
            std::thread::park_timeout(std::time::Duration::from_nanos(wake_at - after));
        }
    }
    // What the producers published last (they are gone now) goes out, and what is
    // still held and due within the bridge's last cycle.
    for e in &mut sends {
        e.send_new()?;
    }
    for e in &mut receives {
        e.take_arrivals(now_ns())?;
        e.publish_due(now_ns(), opts.clock_offset_ns)?;
    }
    report.edges.extend(sends.into_iter().map(|e| e.row));
    report.edges.extend(receives.into_iter().map(|mut e| {
        e.row.latency = e.latency.percentiles();
        e.row.sample_age = e.sample_age.percentiles();
        e.row
    }));
    Ok(report)
}
