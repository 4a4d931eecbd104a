//! The bridge of one host: forwards the blocks of the edges that cross hosts
//! ([`crate::graph::Graph::bridge_plan`]) between this host's iceoryx2 services and Zenoh,
//! with its own metrics and the link faults of `[inject]`. Each direction is woken by
//! what it forwards, with the cycle as the upper bound of a block's wait:
//!
//! 1. **send** (a thread of its own, `bridge-send`): for each topic produced here and read
//!    elsewhere, every block its producer published since the previous pass, taken from
//!    the ring the producer feeds the bridge through
//!    ([`crate::graph::Graph::bridge_ring_name`], 5 ms of its samples: a late pass loses
//!    nothing, a bridge far behind sends fresh blocks), is sent over Zenoh as its bytes,
//!    oldest first (best effort: dropped, never queued, when the link is congested). A
//!    pass runs when a producer rings the bridge's doorbell ([`DOORBELL`]: the producer
//!    notifies it after each publication into the ring), and at least every
//!    [`BridgeOptions::period_ns`] (absolute cycles while nothing rings), so a block
//!    whose notification was not seen (published before the bridge listened) waits at
//!    most a cycle. A ring that overflowed (the bridge stalled) shows as gaps in the
//!    sequence numbers, counted `missed`; after the run the bridge sends what is left in
//!    the rings, so that `forwarded + missed` equals the producer's publications;
//! 2. **receive** (the calling thread, asleep until a block arrives over Zenoh, which
//!    unparks it: [`ZenohNet::receiver_waking`], or until a held block falls due): for
//!    each topic read here and produced elsewhere, every block that arrived is taken, its
//!    sequence number checked (a gap counts the blocks that never came as `lost`), and
//!    the link faults applied ([`LinkFaults`]): lost, or held for the injected delay in a
//!    bounded queue of preallocated slots;
//! 3. **publish**: every held block that is due is published on this host's iceoryx2
//!    service of the topic, in arrival order, and its forward latency recorded: from the
//!    producer's `publish_ns` to this publication (CLOCK_MONOTONIC of two hosts: on one
//!    machine the same clock; between machines corrected by the measured offset
//!    [`BridgeOptions::clock_offset_ns`], and only as good as chrony or PTP make it).
//!
//! **The doorbell** is a wake-up word of the run's kind ([`crate::transport::Wake`]), a
//! futex word in shared memory by default: a producer's notify is one atomic increment
//! plus one `FUTEX_WAKE` only when the bridge sleeps, and the bridge's wait is one
//! `FUTEX_WAIT_BITSET` whose absolute CLOCK_MONOTONIC timeout is its next cycle, so the
//! cycle stays exact when nothing rings. (An iceoryx2 event would cost a unix-datagram
//! `sendto` per publication and a `poll` and `recvfrom` per wake-up, and its timed wait is
//! relative.) Nothing to set up between the processes: the word's file is created by
//! whichever opens it first (its zeros are a valid state), a producer that dies leaves
//! nothing to clean but the file the run removes anyway, and a notification before the
//! bridge listens is only a block sent at the next cycle. With the semaphore kind (whose
//! timed wait returns only at its ticker's next tick, up to 25 ms late) the send side
//! keeps its cycle alone.
//!
//! The send side is a thread of its own because the receive side sleeps in
//! `std::thread::park_timeout`, which Zenoh's callbacks end with an unpark, and one thread
//! cannot sleep on both that and a futex word of another process.
//!
//! A block whose queue is full when it arrives is dropped and counted (`overflow`). The
//! loops allocate nothing themselves after setup; Zenoh's own threads do (see `zenoh.rs`).

use std::sync::atomic::{AtomicBool, Ordering};

use serde::{Deserialize, Serialize};

use super::faults::{Fate, LinkState};
use super::{EdgeReceiver, EdgeSender, IceSender, LinkFaults, NetError, ZenohNet};
use crate::block::PortType;
use crate::clock::now_ns;
use crate::exec::ports::ErasedRing;
use crate::graph::{BridgePlan, Graph};
use crate::metrics::{LatencyRecorder, Percentiles};
use crate::run::RunId;
use crate::transport::{Transport, TransportOptions, Wake};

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
    /// Send cycles run: passes over the sent topics' rings at the cycle
    /// ([`BridgeOptions::period_ns`]), when no producer rang the doorbell within it.
    pub cycles: u64,
    /// Send passes that a producer's notification started ([`DOORBELL`]): a block sent
    /// as it was published, not at the next cycle.
    #[serde(default)]
    pub doorbells: u64,
    /// Times the bridge's threads woke: the send side's cycles and doorbells, and the
    /// receive side's arrivals, held blocks falling due (several of them at once count
    /// once), and a look at the stop flag after 20 ms without any of these.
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

/// The bridge's doorbell in real time: the wake-up word (of the run's kind,
/// [`crate::transport::Wake`]) that a producer whose output its host's bridge sends
/// notifies after each publication into the bridge's ring, and on which the bridge's
/// send side sleeps between its cycles. The same word as the lockstep bridge's
/// ([`super::lockstep::BRIDGE_WAKE`]).
pub const DOORBELL: &str = "wake/bridge/out";

/// Runs the bridge of `plan` on this host's run `run` (its iceoryx2 ports opened with
/// `topts`, whose wake-up kind is the tasks') and Zenoh session `net` until `stop` is
/// set (or [`BridgeOptions::until_ns`]); returns what it did.
///
/// The receive side runs on the calling thread (the Zenoh arrivals unpark it); the send
/// side, when the plan sends anything, on a thread of its own (`bridge-send`, started
/// here, so with the calling thread's scheduling policy and cpus), which sleeps on the
/// [`DOORBELL`] until a producer rings it or its next cycle comes. An error on one side
/// sets `stop`, which ends the other.
pub fn run(
    plan: &BridgePlan,
    run: &RunId,
    topts: &TransportOptions,
    net: &ZenohNet,
    opts: &BridgeOptions,
    stop: &AtomicBool,
) -> Result<BridgeReport, NetError> {
    // The Zenoh publishers are made here and move to the send thread.
    let mut senders = Vec::with_capacity(plan.send.len());
    for (topic, port) in &plan.send {
        senders.push(net.sender(topic, port)?);
    }
    let (sent, received) = std::thread::scope(|s| {
        let send = if plan.send.is_empty() {
            None
        } else {
            let spawned = std::thread::Builder::new()
                .name("bridge-send".into())
                .spawn_scoped(s, || {
                    let r = send_side(plan, run, topts, senders, opts, stop);
                    if r.is_err() {
                        stop.store(true, Ordering::Relaxed);
                    }
                    r
                });
            match spawned {
                Ok(t) => Some(t),
                Err(e) => {
                    stop.store(true, Ordering::Relaxed);
                    return (
                        Err(NetError::Zenoh {
                            what: "bridge".into(),
                            msg: format!("cannot start the send thread: {e}"),
                        }),
                        Ok(ReceiveSide::default()),
                    );
                }
            }
        };
        let received = receive_side(plan, run, topts, net, opts, stop);
        if received.is_err() {
            stop.store(true, Ordering::Relaxed);
        }
        let sent = match send {
            None => Ok(SendSide::default()),
            Some(t) => t.join().unwrap_or_else(|_| {
                Err(NetError::Zenoh {
                    what: "bridge".into(),
                    msg: "the send thread panicked".into(),
                })
            }),
        };
        (sent, received)
    });
    let (sent, received) = (sent?, received?);
    let mut report = BridgeReport {
        host: opts.host.clone(),
        cycles: sent.cycles,
        doorbells: sent.doorbells,
        wakes: sent.wakes + received.wakes,
        overruns: sent.overruns,
        peers_max: received.peers_max,
        ..BridgeReport::default()
    };
    report.edges.extend(sent.edges);
    report.edges.extend(received.edges);
    Ok(report)
}

/// What the send side did.
#[derive(Default)]
struct SendSide {
    cycles: u64,
    doorbells: u64,
    wakes: u64,
    overruns: u64,
    edges: Vec<EdgeReport>,
}

/// The send side (its own thread): a pass over every sent topic's ring at each ring of
/// the [`DOORBELL`] and at least every [`BridgeOptions::period_ns`] (absolute cycles
/// while nothing rings; a pass on a ring moves the next cycle to a period after it).
fn send_side(
    plan: &BridgePlan,
    run: &RunId,
    topts: &TransportOptions,
    senders: Vec<super::ZenohSender>,
    opts: &BridgeOptions,
    stop: &AtomicBool,
) -> Result<SendSide, NetError> {
    let tr = Transport::open_with(run, "bridge.out", topts.clone())?;
    // A semaphore listener's timed wait returns only at its ticker's next tick (up to
    // 25 ms late), which would stretch the cycle: with that kind the send side keeps its
    // cycle alone (the producers' notifications find no listener).
    let bell = match topts.wake {
        Wake::Semaphore => None,
        Wake::Futex | Wake::Iceoryx2 => Some(tr.listener(DOORBELL)?),
    };
    let mut sends = Vec::with_capacity(plan.send.len());
    for (k, ((topic, port), to)) in plan.send.iter().zip(senders).enumerate() {
        sends.push(SendEdge {
            port: *port,
            last_seq: None,
            from: open_ring(&tr, plan, k)?,
            row: EdgeReport {
                topic: topic.clone(),
                direction: "send".into(),
                key: to.key().to_owned(),
                ..EdgeReport::default()
            },
            to,
        });
    }
    let mut out = SendSide::default();
    let period = opts.period_ns.max(1);
    let mut next = now_ns();
    let mut rung = false;
    while !stop.load(Ordering::Relaxed) && opts.until_ns.is_none_or(|u| now_ns() < u) {
        let now = now_ns();
        out.wakes += 1;
        if now >= next {
            if now >= next + period {
                out.overruns += 1;
            }
            for e in &mut sends {
                e.send_new()?;
            }
            out.cycles += 1;
            next += period;
            if next + 100 * period < now {
                // Far behind (a stall): resume from now instead of running the missed cycles.
                next = now;
            }
        } else if rung {
            for e in &mut sends {
                e.send_new()?;
            }
            out.doorbells += 1;
            // The cycle bounds the wait since the last pass: no timed pass sooner.
            next = next.max(now + period);
        }
        // Asleep until a producer rings or the next cycle; at most STOP_CHECK_NS, so that
        // a stop is seen whatever the cycle.
        let wake_at = next.min(now_ns() + STOP_CHECK_NS);
        rung = match &bell {
            Some(l) => l.wait_until(wake_at)?,
            None => {
                crate::clock::sleep_until_ns(wake_at);
                false
            }
        };
    }
    // What the producers published last (they are gone now) goes out.
    for e in &mut sends {
        e.send_new()?;
    }
    out.edges = sends.into_iter().map(|e| e.row).collect();
    Ok(out)
}

/// What the receive side did.
#[derive(Default)]
struct ReceiveSide {
    wakes: u64,
    peers_max: u64,
    edges: Vec<EdgeReport>,
}

/// The receive side (the calling thread): asleep until an arrival unparks it or a held
/// block falls due.
fn receive_side(
    plan: &BridgePlan,
    run: &RunId,
    topts: &TransportOptions,
    net: &ZenohNet,
    opts: &BridgeOptions,
    stop: &AtomicBool,
) -> Result<ReceiveSide, NetError> {
    let tr = Transport::open_with(run, "bridge.in", topts.clone())?;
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
            to: IceSender::open(&tr, topic, port)?,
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
    let mut out = ReceiveSide::default();
    let mut last_peer_check = 0u64;
    while !stop.load(Ordering::Relaxed) && opts.until_ns.is_none_or(|u| now_ns() < u) {
        let now = now_ns();
        out.wakes += 1;
        for e in &mut receives {
            e.take_arrivals(now)?;
            e.publish_due(now, opts.clock_offset_ns)?;
        }
        // The peer count is a query of the session: once a second, off the per-cycle path.
        if now.saturating_sub(last_peer_check) > 1_000_000_000 {
            last_peer_check = now;
            out.peers_max = out.peers_max.max(net.peers() as u64);
        }
        // Asleep until the next held block's due time (an injected delay) or an arrival
        // (which unparks this thread); at most STOP_CHECK_NS, so that a stop is seen.
        let after = now_ns();
        let wake_at = receives
            .iter()
            .filter_map(ReceiveEdge::next_due)
            .fold(after + STOP_CHECK_NS, u64::min);
        if wake_at > after {
            std::thread::park_timeout(std::time::Duration::from_nanos(wake_at - after));
        }
    }
    // What is still held and due goes out.
    for e in &mut receives {
        e.take_arrivals(now_ns())?;
        e.publish_due(now_ns(), opts.clock_offset_ns)?;
    }
    out.edges = receives
        .into_iter()
        .map(|mut e| {
            e.row.latency = e.latency.percentiles();
            e.row.sample_age = e.sample_age.percentiles();
            e.row
        })
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_doorbell_is_the_lockstep_bridges_word() {
        assert_eq!(
            super::DOORBELL,
            format!("wake/{}", super::super::lockstep::BRIDGE_WAKE)
        );
    }
}
