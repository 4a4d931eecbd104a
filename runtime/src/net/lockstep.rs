//! The bridge of one host in lockstep (`launch --hosts FILE --mode lockstep`): a lockstep
//! participant on each side of a crossing edge, so that a consumer on another host sees
//! exactly the samples it would on its producer's host.
//!
//! - **On the producer's host** the bridge is a consumer of the topic: the producer
//!   publishes every sample into the bridge's ring too
//!   ([`crate::graph::Graph::bridge_ring_name`]) and notifies the bridge's wake-up word
//!   ([`BRIDGE_WAKE`]) after each publication into that ring; the
//!   bridge sends each block over Zenoh, in order, reliably (congestion control Block, a
//!   tcp link: nothing lost).
//! - **On the consumer's host** the bridge is the topic's producer: it publishes every
//!   block that arrives, in order, on the host's own iceoryx2 service of the topic and
//!   notifies the wake-up words of the tasks there that read it.
//! - **Acks** travel the same way: a producer that must not overrun a consumer on
//!   another host reads that consumer's output header on its own host
//!   ([`crate::graph::Graph::carried`] adds those outputs to the bridges' topics), so the
//!   consumer's progress goes back as its own publications.
//!
//! Every wait of the lockstep keeps its own stall detection (a task that does not get its
//! input within 10 s fails naming it), and the bridge's waits are bounded too:
//!
//! - **Start**: each bridge declares its Zenoh subscribers, then a liveliness token
//!   `ctl/armed/<host>`; a sending bridge sends nothing before every host it sends to is
//!   armed (a put before the remote subscriber is known would be lost), up to
//!   [`ARM_TIMEOUT`], then fails naming the hosts that never armed.
//! - **End**: a node holds `ctl/running/<host>` while its tasks run; a sending bridge,
//!   stopped once its own tasks are gone, keeps forwarding until no host it sends to is
//!   running (their last releases may still need its last blocks), up to
//!   [`DRAIN_TIMEOUT`]. A host that dies loses its tokens with its session.
//!
//! Unlike the real-time bridge ([`super::bridge`]) this one has no cycle of its own (it
//! runs on the wake-ups) and injects no link faults (lockstep is the oracle). Zenoh
//! allocates per block (a put copies it into a Zenoh buffer); an arrival is copied into
//! a buffer of a preallocated pool ([`super::BufferPool`], 64 of the largest block's
//! size), given back once published, so the bridge's own side allocates nothing per
//! block while no more than the pool's buffers are in flight.

use std::collections::BTreeSet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use super::bridge::{BridgeReport, EdgeReport};

/// Buffers of the arrivals' pool: more than the blocks a lockstep run has in flight
/// across one bridge (each producer waits for its consumers' acks).
const POOL_BUFFERS: usize = 64;
use super::{EdgeSender, IceSender, NetError, ZenohNet};
use crate::clock::now_ns;
use crate::graph::BridgePlan;
use crate::metrics::LatencyRecorder;
use crate::run::RunId;
use crate::transport::{Notifier, Transport, TransportOptions};

/// The wake-up word a lockstep task whose output crosses hosts notifies after each
/// publication (`wake/<BRIDGE_WAKE>`): its host's bridge listens on it. Never a task's
/// or a kind's word (a task name has no `/`).
pub const BRIDGE_WAKE: &str = "bridge/out";

/// The longest a sending bridge waits for the hosts it sends to to arm.
pub const ARM_TIMEOUT: Duration = Duration::from_secs(60);

/// The longest a stopped sending bridge keeps forwarding for hosts still running.
pub const DRAIN_TIMEOUT: Duration = Duration::from_secs(10);

/// The token a node holds while its tasks run (`ctl/running/<host>`).
pub fn running_token(host: &str) -> String {
    format!("running/{host}")
}

fn err(what: &str, msg: String) -> NetError {
    NetError::Zenoh {
        what: what.into(),
        msg,
    }
}

/// Runs host `host`'s lockstep bridge of `plan` on the run `run` (its iceoryx2 ports
/// opened with `topts`, the tasks' wake-up kind) and the Zenoh session `net`, until
/// `stop` is set and no host it sends to runs any more (see the module doc).
pub fn run(
    host: &str,
    plan: &BridgePlan,
    run: &RunId,
    topts: &TransportOptions,
    net: &ZenohNet,
    stop: &AtomicBool,
) -> Result<BridgeReport, NetError> {
    // Receive side first: subscribers, then the armed token.
    let (tx, rx) = mpsc::channel::<(usize, Vec<u8>)>();
    let largest = plan.receive.iter().map(|(_, p)| p.size).max().unwrap_or(0);
    let pool = super::BufferPool::with(POOL_BUFFERS, largest);
    let mut forwards = Vec::with_capacity(plan.receive.len());
    for (j, (topic, port)) in plan.receive.iter().enumerate() {
        forwards.push(net.forward_all(topic, port, j, tx.clone(), pool.clone())?);
    }
    drop(tx);
    let _armed = net.token(&format!("armed/{host}"))?;
    let mut report = BridgeReport {
        host: host.to_owned(),
        ..BridgeReport::default()
    };
    let (sends, receives) = std::thread::scope(|s| {
        let receiver = s.spawn(|| receive(plan, run, topts, &forwards, rx, &pool, stop));
        let sent = send(host, plan, run, topts, net, stop, &mut report);
        // The receive side ends with the stop; an error on the send side stops it too.
        stop.store(true, Ordering::Relaxed);
        let got = receiver
            .join()
            .unwrap_or_else(|_| Err(err("bridge", "the receive thread panicked".into())));
        (sent, got)
    });
    report.edges.extend(sends?);
    report.edges.extend(receives?);
    Ok(report)
}

fn send(
    host: &str,
    plan: &BridgePlan,
    run: &RunId,
    topts: &TransportOptions,
    net: &ZenohNet,
    stop: &AtomicBool,
    report: &mut BridgeReport,
) -> Result<Vec<EdgeReport>, NetError> {
    let tr = Transport::open_with(run, "bridge.out", topts.clone())?;
    let listener = tr.listener(&format!("wake/{BRIDGE_WAKE}"))?;
    let mut edges = Vec::with_capacity(plan.send.len());
    for (k, (topic, port)) in plan.send.iter().enumerate() {
        let to = net.reliable_sender(topic, port)?;
        let row = EdgeReport {
            topic: topic.clone(),
            direction: "send".into(),
            key: to.key().to_owned(),
            ..EdgeReport::default()
        };
        edges.push((
            *port,
            None::<u64>,
            super::bridge::open_ring(&tr, plan, k)?,
            to,
            row,
        ));
    }
    let dests: BTreeSet<&String> = plan.send_to.iter().flatten().collect();
    if !dests.is_empty() {
        // Every host we send to has its subscribers declared (its armed token), and
        // each publisher knows one.
        let t0 = Instant::now();
        loop {
            let armed = net.tokens("armed", Duration::from_millis(500))?;
            let missing: Vec<&str> = dests
                .iter()
                .filter(|h| !armed.contains(h))
                .map(|h| h.as_str())
                .collect();
            let matched = edges
                .iter()
                .map(|e| e.3.matching())
                .collect::<Result<Vec<bool>, _>>()?
                .into_iter()
                .all(|m| m);
            if missing.is_empty() && matched {
                break;
            }
            if stop.load(Ordering::Relaxed) {
                return Err(err(
                    "lockstep bridge",
                    format!("{host}: stopped before hosts {missing:?} armed"),
                ));
            }
            if t0.elapsed() > ARM_TIMEOUT {
                return Err(err(
                    "lockstep bridge",
                    format!(
                        "{host}: hosts {missing:?} did not declare their bridges within {} s",
                        ARM_TIMEOUT.as_secs()
                    ),
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    let mut pass = |report: &mut BridgeReport| -> Result<(), NetError> {
        for (port, last, from, to, row) in edges.iter_mut() {
            let mut failed = None;
            from.take_each_bytes(&mut |bytes| {
                if let Some(h) = port.header_in(bytes) {
                    row.missed += h.seq.saturating_sub(last.map_or(0, |l| l + 1));
                    *last = Some(h.seq);
                }
                if failed.is_none() {
                    match to.send(bytes) {
                        Ok(()) => row.forwarded += 1,
                        Err(x) => failed = Some(x),
                    }
                }
            })?;
            if let Some(x) = failed {
                return Err(x);
            }
        }
        report.cycles += 1;
        Ok(())
    };
    while !stop.load(Ordering::Relaxed) {
        listener.wait(Duration::from_millis(20))?;
        pass(report)?;
    }
    // Our tasks are gone: what they published last goes out, and we keep forwarding
    // (nothing more comes) until the hosts we send to have ended.
    pass(report)?;
    let t0 = Instant::now();
    while !dests.is_empty() && t0.elapsed() < DRAIN_TIMEOUT {
        let running = net.tokens("running", Duration::from_millis(500))?;
        if !dests.iter().any(|h| running.contains(h)) {
            break;
        }
        pass(report)?;
        std::thread::sleep(Duration::from_millis(10));
    }
    report.peers_max = net.peers() as u64;
    Ok(edges.into_iter().map(|e| e.4).collect())
}

fn receive(
    plan: &BridgePlan,
    run: &RunId,
    topts: &TransportOptions,
    forwards: &[super::ZenohForward],
    rx: mpsc::Receiver<(usize, Vec<u8>)>,
    pool: &super::BufferPool,
    stop: &AtomicBool,
) -> Result<Vec<EdgeReport>, NetError> {
    let tr = Transport::open_with(run, "bridge.in", topts.clone())?;
    // One notifier per word, each edge with the indices of its words.
    let mut notifiers: Vec<(String, Notifier)> = Vec::new();
    let mut words: Vec<Vec<usize>> = Vec::with_capacity(plan.receive.len());
    for j in 0..plan.receive.len() {
        let mut v = Vec::new();
        for w in plan.wake.get(j).into_iter().flatten() {
            let k = match notifiers.iter().position(|(n, _)| n == w) {
                Some(k) => k,
                None => {
                    notifiers.push((w.clone(), tr.notifier(&format!("wake/{w}"))?));
                    notifiers.len() - 1
                }
            };
            v.push(k);
        }
        words.push(v);
    }
    struct Edge {
        to: IceSender,
        last_seq: Option<u64>,
        latency: LatencyRecorder,
        row: EdgeReport,
    }
    let mut edges = Vec::with_capacity(plan.receive.len());
    for (j, (topic, port)) in plan.receive.iter().enumerate() {
        edges.push(Edge {
            to: IceSender::open(&tr, topic, port)?,
            last_seq: None,
            latency: LatencyRecorder::new(),
            row: EdgeReport {
                topic: topic.clone(),
                direction: "receive".into(),
                key: forwards[j].key().to_owned(),
                ..EdgeReport::default()
            },
        });
    }
    while !stop.load(Ordering::Relaxed) {
        match rx.recv_timeout(Duration::from_millis(10)) {
            Ok((j, bytes)) => {
                let (port, e) = (&plan.receive[j].1, &mut edges[j]);
                e.row.arrived += 1;
                let Some(h) = port.header_in(&bytes) else {
                    return Err(NetError::Size {
                        key: e.row.key.clone(),
                        got: bytes.len(),
                        want: port.size,
                    });
                };
                if let Some(l) = e.last_seq {
                    e.row.lost += h.seq.saturating_sub(l + 1);
                }
                e.last_seq = Some(h.seq);
                e.to.send(&bytes)?;
                e.latency.record_between(h.publish_ns, now_ns());
                e.row.forwarded += 1;
                e.row.queue_max = e.row.queue_max.max(1);
                for &k in &words[j] {
                    notifiers[k].1.notify()?;
                }
                pool.give(bytes);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {
                // A consumer that connected after our last publication gets it now.
                for e in &edges {
                    e.to.update_connections()?;
                }
                for (_, n) in &notifiers {
                    n.notify()?;
                }
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    Ok(edges
        .into_iter()
        .map(|mut e| {
            e.row.latency = e.latency.percentiles();
            e.row
        })
        .collect())
}
