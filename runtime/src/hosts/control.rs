//! The control exchange of a multi-host run over Zenoh, on keys
//! `flotilla/<domain>/ctl/...`:
//!
//! - `ready/<host>`: a node announces (repeatedly, until it has the epoch) that its tasks
//!   are ready;
//! - `epoch`: the launcher publishes the common epoch T0 (8 bytes, little-endian
//!   CLOCK_MONOTONIC ns of the launcher's clock), a few times;
//! - `clock/<host>`: a node answers a query with its CLOCK_MONOTONIC now; the launcher
//!   measures each host's offset from the round trip ([`measure_offset`]): offset = the
//!   host's reading minus the midpoint of the query's send and reply times, taken at the
//!   smallest of several round trips (Cristian's method). Within one machine (namespaces
//!   share CLOCK_MONOTONIC) it is about 0; between machines it is whatever chrony or PTP
//!   leave, which the runtime expects to be small next to a period.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use zenoh::handlers::FifoChannelHandler;
use zenoh::query::Queryable;
use zenoh::sample::Sample;
use zenoh::Wait;

use crate::clock::now_ns;
use crate::net::{NetError, ZenohNet};

fn zerr(what: &str) -> impl FnOnce(zenoh::Error) -> NetError + '_ {
    move |e| NetError::Zenoh {
        what: what.to_owned(),
        msg: e.to_string(),
    }
}

fn key(net: &ZenohNet, rest: &str) -> String {
    format!("flotilla/{}/ctl/{rest}", net.domain())
}

fn u64_of(s: &Sample) -> Option<u64> {
    let b = s.payload().to_bytes();
    Some(u64::from_le_bytes(b.as_ref().try_into().ok()?))
}

/// A node's answer to clock queries (kept alive while held).
pub struct ClockServer {
    _q: Queryable<()>,
}

/// Answers `clock/<host>` queries with this process's CLOCK_MONOTONIC now.
pub fn serve_clock(net: &ZenohNet, host: &str) -> Result<ClockServer, NetError> {
    let k = key(net, &format!("clock/{host}"));
    let q = net
        .session()
        .declare_queryable(k.clone())
        .callback(move |query| {
            let now = now_ns().to_le_bytes();
            let _ = query.reply(query.key_expr().clone(), now.to_vec()).wait();
        })
        .wait()
        .map_err(zerr("declare clock queryable"))?;
    Ok(ClockServer { _q: q })
}

/// A host's clock offset from this one, measured by round trip.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockOffset {
    /// The host's clock minus this one's (ns).
    pub offset_ns: i64,
    /// The round trip of the best of the exchanges (ns): the offset's uncertainty is
    /// at most half of it.
    pub rtt_ns: u64,
    /// Exchanges that got an answer.
    pub samples: u32,
}

/// Measures `host`'s clock offset with `n` queries (`None`: no answer at all).
pub fn measure_offset(net: &ZenohNet, host: &str, n: u32) -> Option<ClockOffset> {
    let k = key(net, &format!("clock/{host}"));
    let mut best: Option<ClockOffset> = None;
    let mut samples = 0;
    for _ in 0..n {
        let t0 = now_ns();
        let Ok(replies) = net
            .session()
            .get(k.clone())
            .timeout(Duration::from_millis(500))
            .wait()
        else {
            continue;
        };
        let Ok(reply) = replies.recv() else { continue };
        let t1 = now_ns();
        let Some(remote) = reply.result().ok().and_then(u64_of) else {
            continue;
        };
        samples += 1;
        let rtt = t1 - t0;
        let mid = t0 + rtt / 2;
        if best.is_none_or(|b| rtt < b.rtt_ns) {
            best = Some(ClockOffset {
                offset_ns: remote as i64 - mid as i64,
                rtt_ns: rtt,
                samples: 0,
            });
        }
    }
    best.map(|b| ClockOffset { samples, ..b })
}

/// The launcher's view of which hosts are ready.
pub struct ReadyWatch {
    sub: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    ready: BTreeSet<String>,
    prefix: String,
}

impl ReadyWatch {
    /// Subscribes to every host's `ready/<host>`.
    pub fn new(net: &ZenohNet) -> Result<ReadyWatch, NetError> {
        let prefix = key(net, "ready/");
        let sub = net
            .session()
            .declare_subscriber(format!("{prefix}*"))
            .wait()
            .map_err(zerr("declare ready subscriber"))?;
        Ok(ReadyWatch {
            sub,
            ready: BTreeSet::new(),
            prefix,
        })
    }

    /// The hosts that announced readiness so far.
    pub fn poll(&mut self) -> &BTreeSet<String> {
        while let Ok(Some(s)) = self.sub.try_recv() {
            if let Some(h) = s.key_expr().as_str().strip_prefix(&self.prefix) {
                self.ready.insert(h.to_owned());
            }
        }
        &self.ready
    }
}

/// Publishes the common epoch (a few times, 20 ms apart: a node subscribed before it
/// announced readiness, and repeats are harmless).
pub fn publish_epoch(net: &ZenohNet, epoch_ns: u64) -> Result<(), NetError> {
    let k = key(net, "epoch");
    for _ in 0..5 {
        net.session()
            .put(k.clone(), epoch_ns.to_le_bytes().to_vec())
            .wait()
            .map_err(zerr("put epoch"))?;
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// A node's wait for the epoch.
pub struct EpochWait {
    sub: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
    ready_key: String,
}

impl EpochWait {
    /// Subscribes to `epoch` (before announcing readiness).
    pub fn new(net: &ZenohNet, host: &str) -> Result<EpochWait, NetError> {
        let sub = net
            .session()
            .declare_subscriber(key(net, "epoch"))
            .wait()
            .map_err(zerr("declare epoch subscriber"))?;
        Ok(EpochWait {
            sub,
            ready_key: key(net, &format!("ready/{host}")),
        })
    }

    /// Announces readiness every 50 ms until the epoch arrives (or `timeout`).
    pub fn wait(&self, net: &ZenohNet, timeout: Duration) -> Result<u64, String> {
        let t0 = Instant::now();
        let mut last_put: Option<Instant> = None;
        while t0.elapsed() < timeout {
            if last_put.is_none_or(|t| t.elapsed() > Duration::from_millis(50)) {
                net.session()
                    .put(self.ready_key.clone(), Vec::<u8>::new())
                    .wait()
                    .map_err(|e| format!("announce ready: {e}"))?;
                last_put = Some(Instant::now());
            }
            match self.sub.recv_timeout(Duration::from_millis(10)) {
                Ok(Some(s)) => {
                    if let Some(e) = u64_of(&s) {
                        return Ok(e);
                    }
                }
                Ok(None) => {}
                Err(e) => return Err(format!("epoch subscriber: {e}")),
            }
        }
        Err(format!(
            "no epoch from the launcher within {} s",
            timeout.as_secs_f64()
        ))
    }
}
