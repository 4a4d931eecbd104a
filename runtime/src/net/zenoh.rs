//! The Zenoh side of an edge: one peer-mode session per process ([`ZenohNet`]), with
//! explicit endpoints, multicast scouting off and no router, and its publishers and
//! subscribers as [`EdgeSender`] / [`EdgeReceiver`].
//!
//! Zenoh runs its own threads (a tokio runtime inside the session); its calls here use
//! its synchronous API (`Wait`). A send copies the block's bytes into a Zenoh buffer (an
//! allocation), a receive takes the bytes Zenoh's threads queued: the bridge that uses
//! them is no real-time task, and its cost is what `flotilla-bench zenoh` measures.

use serde::{Deserialize, Serialize};
use zenoh::handlers::{RingChannel, RingChannelHandler};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::Wait;

use super::{edge_key, EdgeReceiver, EdgeSender, NetError};
use crate::block::PortType;

/// How a process's Zenoh session reaches the others: peer mode, explicit endpoints
/// (`tcp/ADDR:PORT` or `udp/ADDR:PORT`), no multicast scouting.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohOptions {
    /// Endpoints this session listens on.
    #[serde(default)]
    pub listen: Vec<String>,
    /// Endpoints of the other peers (or of a router) this session connects to.
    #[serde(default)]
    pub connect: Vec<String>,
    /// Zenoh's low-latency unicast transport (`transport/unicast/lowlatency`, QoS off):
    /// no batching queue, and no fragmentation: a block must fit one batch (64 KiB less
    /// Zenoh's headers). Used by
    /// `flotilla-bench zenoh`; the hosts' bridges keep the ordinary transport, because
    /// with it the seven-host mesh failed to come up or hung: a lock cycle inside Zenoh
    /// 1.10.2, the routing lock held across the low-latency link's blocking send
    /// (docs/multi-host.md, "Zenoh's threads").
    #[serde(default)]
    pub lowlatency: bool,
}

fn zerr(what: impl Into<String>) -> impl FnOnce(zenoh::Error) -> NetError {
    let what = what.into();
    move |e| NetError::Zenoh {
        what,
        msg: e.to_string(),
    }
}

impl ZenohOptions {
    /// The session's Zenoh configuration.
    pub fn config(&self) -> Result<zenoh::Config, NetError> {
        let mut c = zenoh::Config::default();
        let set = |c: &mut zenoh::Config, k: &str, v: String| {
            c.insert_json5(k, &v)
                .map_err(zerr(format!("config {k} = {v}")))
        };
        set(&mut c, "mode", "\"peer\"".into())?;
        set(&mut c, "scouting/multicast/enabled", "false".into())?;
        let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        set(&mut c, "listen/endpoints", list(&self.listen))?;
        set(&mut c, "connect/endpoints", list(&self.connect))?;
        // Keep trying the peers that are not up yet (hosts start in any order).
        set(&mut c, "connect/timeout_ms", "-1".into())?;
        set(&mut c, "connect/exit_on_failure", "false".into())?;
        set(&mut c, "listen/exit_on_failure", "true".into())?;
        if self.lowlatency {
            set(&mut c, "transport/unicast/qos/enabled", "false".into())?;
            set(&mut c, "transport/unicast/lowlatency", "true".into())?;
        }
        Ok(c)
    }
}

/// The environment variable Zenoh reads, once per process, for its threads' layout.
pub const RUNTIME_ENV: &str = "ZENOH_RUNTIME";

/// The threads' layout Flotilla gives the Zenoh processes it starts (bridges' nodes,
/// benchmark peers), unless [`RUNTIME_ENV`] is set already: Zenoh's acceptor runtime
/// handed over to its receiving runtime. A link's socket belongs to the runtime that
/// accepted it, and its reads run in the receiving one; apart, every arrival woke one
/// thread that woke another (an eventfd between two tokio runtimes). Handed over, the
/// receiving thread is woken by the socket itself. `flotilla-bench zenoh`, 200 B, p50
/// alternated against Zenoh's default layout in one sitting: 120.5 -> 84.9 us with the
/// low-latency transport, 143.1 -> 108.7 us with the ordinary one
/// (docs/multi-host.md, "Zenoh's threads").
pub const RUNTIME_DEFAULT: &str = "(acc: (handover: rx))";

/// Gives `cmd` (a process that opens a Zenoh session) [`RUNTIME_DEFAULT`] unless this
/// process's environment sets [`RUNTIME_ENV`] (then the child inherits that).
pub fn set_runtime_env(cmd: &mut std::process::Command) {
    if std::env::var_os(RUNTIME_ENV).is_none() {
        cmd.env(RUNTIME_ENV, RUNTIME_DEFAULT);
    }
}

/// One Zenoh session of a process, in one domain (a run's identity: part of every key).
pub struct ZenohNet {
    session: zenoh::Session,
    domain: String,
}

impl core::fmt::Debug for ZenohNet {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("ZenohNet")
            .field("domain", &self.domain)
            .field("zid", &self.session.zid())
            .finish_non_exhaustive()
    }
}

impl ZenohNet {
    /// Opens a peer session with `options` in `domain`.
    pub fn open(options: &ZenohOptions, domain: &str) -> Result<ZenohNet, NetError> {
        if !super::valid_key_part(domain) {
            return Err(NetError::Zenoh {
                what: "domain".into(),
                msg: format!("{domain:?} is not a key-expression chunk"),
            });
        }
        let session = zenoh::open(options.config()?)
            .wait()
            .map_err(zerr("open session"))?;
        Ok(ZenohNet {
            session,
            domain: domain.to_owned(),
        })
    }

    /// The run's domain.
    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// The underlying session (for control messages: epoch, clock offsets).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// How many other Zenoh peers this session is connected to now.
    pub fn peers(&self) -> usize {
        self.session.info().peers_zid().wait().count()
    }

    /// The sending end of the edge carrying `topic` (blocks of `port`).
    pub fn sender(&self, topic: &str, port: &PortType) -> Result<ZenohSender, NetError> {
        self.declare_sender(topic, port, CongestionControl::Drop)
    }

    /// Lockstep: the reliable sending end of the edge carrying `topic`. Congestion
    /// control Block: a put waits for room in the link's queue, never drops (on a tcp
    /// link, the reliable one, nothing is lost and the order is kept).
    pub fn reliable_sender(&self, topic: &str, port: &PortType) -> Result<ZenohSender, NetError> {
        self.declare_sender(topic, port, CongestionControl::Block)
    }

    fn declare_sender(
        &self,
        topic: &str,
        port: &PortType,
        congestion: CongestionControl,
    ) -> Result<ZenohSender, NetError> {
        let key = edge_key(&self.domain, topic, port);
        let publisher = self
            .session
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(zerr(format!("declare publisher {key}")))?;
        Ok(ZenohSender {
            publisher,
            key,
            sent: 0,
        })
    }

    /// Lockstep: every block that arrives on the edge carrying `topic` goes, in order,
    /// into `tx` as `(index, bytes)` (one channel for all of a bridge's edges; nothing is
    /// dropped: the channel is unbounded, and in lockstep the acks bound what is in
    /// flight). The bytes are copied into a buffer taken from `pool` (the reader gives
    /// each back once it has published the block), so that once the pool holds as many
    /// buffers as are in flight no arrival allocates; an empty pool gives a new one. A
    /// payload of another size is passed on for the reader to refuse.
    pub fn forward_all(
        &self,
        topic: &str,
        port: &PortType,
        index: usize,
        tx: std::sync::mpsc::Sender<(usize, Vec<u8>)>,
        pool: BufferPool,
    ) -> Result<ZenohForward, NetError> {
        let key = edge_key(&self.domain, topic, port);
        let subscriber = self
            .session
            .declare_subscriber(key.clone())
            .callback(move |sample: Sample| {
                let mut v = pool.take();
                v.clear();
                v.extend_from_slice(&sample.payload().to_bytes());
                let _ = tx.send((index, v));
            })
            .wait()
            .map_err(zerr(format!("declare subscriber {key}")))?;
        Ok(ZenohForward {
            _subscriber: subscriber,
            key,
        })
    }

    /// Declares the liveliness token `flotilla/<domain>/ctl/<rest>` (alive while held, and
    /// while this session lives: a host that dies loses its tokens).
    pub fn token(&self, rest: &str) -> Result<Token, NetError> {
        let key = format!("flotilla/{}/ctl/{rest}", self.domain);
        let t = self
            .session
            .liveliness()
            .declare_token(key.clone())
            .wait()
            .map_err(zerr(format!("declare token {key}")))?;
        Ok(Token { _token: t })
    }

    /// The last chunks of the live tokens `flotilla/<domain>/ctl/<prefix>/*` (e.g. the
    /// hosts that declared `armed/<host>`), asking the peers (at most `timeout`).
    pub fn tokens(
        &self,
        prefix: &str,
        timeout: std::time::Duration,
    ) -> Result<Vec<String>, NetError> {
        let key = format!("flotilla/{}/ctl/{prefix}/*", self.domain);
        let replies = self
            .session
            .liveliness()
            .get(key.clone())
            .timeout(timeout)
            .wait()
            .map_err(zerr(format!("liveliness get {key}")))?;
        let mut v = Vec::new();
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result() {
                if let Some(last) = s.key_expr().as_str().rsplit('/').next() {
                    if !v.iter().any(|x| x == last) {
                        v.push(last.to_owned());
                    }
                }
            }
        }
        Ok(v)
    }

    /// The receiving end of the edge carrying `topic`, queueing at most `depth` blocks
    /// (the oldest is overwritten when full).
    pub fn receiver(
        &self,
        topic: &str,
        port: &PortType,
        depth: usize,
    ) -> Result<ZenohReceiver, NetError> {
        self.receiver_waking(topic, port, depth, None)
    }

    /// [`ZenohNet::receiver`] that also unparks the thread `wake` after every arrival (in
    /// Zenoh's receiving thread, once the block is queued): a thread that sleeps in
    /// `std::thread::park_timeout` between its other work takes the block at once instead
    /// of at its next cycle (the real-time bridge).
    pub fn receiver_waking(
        &self,
        topic: &str,
        port: &PortType,
        depth: usize,
        wake: Option<std::thread::Thread>,
    ) -> Result<ZenohReceiver, NetError> {
        use zenoh::handlers::IntoHandler;
        let key = edge_key(&self.domain, topic, port);
        let (queue, handler) = RingChannel::new(depth.max(1)).into_handler();
        let declare = self.session.declare_subscriber(key.clone());
        let subscriber = match wake {
            Some(t) => declare
                .with((
                    move |sample: Sample| {
                        queue.call(sample);
                        t.unpark();
                    },
                    handler,
                ))
                .wait(),
            None => declare.with((queue, handler)).wait(),
        }
        .map_err(zerr(format!("declare subscriber {key}")))?;
        Ok(ZenohReceiver {
            subscriber,
            key,
            size: port.size,
            received: 0,
        })
    }
}

/// Lockstep: the buffers an arrival is copied into ([`ZenohNet::forward_all`]), shared by
/// the Zenoh callbacks that fill them and the bridge thread that gives them back.
#[derive(Debug, Clone, Default)]
pub struct BufferPool(std::sync::Arc<std::sync::Mutex<Vec<Vec<u8>>>>);

impl BufferPool {
    /// A pool of `n` buffers of `size` bytes' capacity each.
    pub fn with(n: usize, size: usize) -> BufferPool {
        BufferPool(std::sync::Arc::new(std::sync::Mutex::new(
            (0..n).map(|_| Vec::with_capacity(size)).collect(),
        )))
    }

    /// A buffer: one given back earlier, or a new one when none is left.
    pub fn take(&self) -> Vec<u8> {
        self.0
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .pop()
            .unwrap_or_default()
    }

    /// Gives `v` back for a later arrival.
    pub fn give(&self, v: Vec<u8>) {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).push(v);
    }

    /// Buffers in the pool now.
    pub fn len(&self) -> usize {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).len()
    }

    /// Whether the pool holds no buffer now.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A liveliness token ([`ZenohNet::token`]); undeclared when dropped.
pub struct Token {
    _token: zenoh::liveliness::LivelinessToken,
}

/// Lockstep: a subscriber that forwards every block ([`ZenohNet::forward_all`]).
pub struct ZenohForward {
    _subscriber: zenoh::pubsub::Subscriber<()>,
    key: String,
}

impl ZenohForward {
    /// The edge's key expression.
    pub fn key(&self) -> &str {
        &self.key
    }
}

/// The Zenoh publisher of one edge.
pub struct ZenohSender {
    publisher: zenoh::pubsub::Publisher<'static>,
    key: String,
    sent: u64,
}

impl ZenohSender {
    /// The edge's key expression.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Whether a subscriber of the key is known to this session now.
    pub fn matching(&self) -> Result<bool, NetError> {
        Ok(self
            .publisher
            .matching_status()
            .wait()
            .map_err(zerr(format!("matching status {}", self.key)))?
            .matching())
    }
}

impl EdgeSender for ZenohSender {
    fn send(&mut self, bytes: &[u8]) -> Result<(), NetError> {
        self.publisher
            .put(bytes)
            .wait()
            .map_err(zerr(format!("put {}", self.key)))?;
        self.sent += 1;
        Ok(())
    }
    fn sent(&self) -> u64 {
        self.sent
    }
}

/// The Zenoh subscriber of one edge, with its bounded queue.
pub struct ZenohReceiver {
    subscriber: zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>,
    key: String,
    size: usize,
    received: u64,
}

impl ZenohReceiver {
    /// The edge's key expression.
    pub fn key(&self) -> &str {
        &self.key
    }
}

impl EdgeReceiver for ZenohReceiver {
    fn recv(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<bool, NetError> {
        let Some(sample) = self
            .subscriber
            .try_recv()
            .map_err(zerr(format!("receive {}", self.key)))?
        else {
            return Ok(false);
        };
        let bytes = sample.payload().to_bytes();
        if bytes.len() != self.size {
            return Err(NetError::Size {
                key: self.key.clone(),
                got: bytes.len(),
                want: self.size,
            });
        }
        self.received += 1;
        f(&bytes);
        Ok(true)
    }
    fn received(&self) -> u64 {
        self.received
    }
}

#[cfg(test)]
mod tests {
    use super::{set_runtime_env, BufferPool, RUNTIME_DEFAULT, RUNTIME_ENV};

    #[test]
    fn a_started_zenoh_process_gets_the_handover_unless_the_user_set_the_layout() {
        let mut c = std::process::Command::new("true");
        set_runtime_env(&mut c);
        let given: Vec<_> = c
            .get_envs()
            .filter(|(k, _)| *k == RUNTIME_ENV)
            .map(|(_, v)| v.map(|v| v.to_owned()))
            .collect();
        match std::env::var_os(RUNTIME_ENV) {
            // The user's layout is inherited, not overridden.
            Some(_) => assert!(given.is_empty(), "{given:?}"),
            None => assert_eq!(given, vec![Some(RUNTIME_DEFAULT.into())]),
        }
        // The child really gets it, whichever it is.
        let mut c = std::process::Command::new("sh");
        c.args(["-c", &format!("printf %s \"${RUNTIME_ENV}\"")]);
        set_runtime_env(&mut c);
        let out = c.output().unwrap();
        let want = std::env::var(RUNTIME_ENV).unwrap_or_else(|_| RUNTIME_DEFAULT.into());
        assert_eq!(String::from_utf8_lossy(&out.stdout), want);
    }

    #[test]
    fn a_buffer_given_back_is_taken_again_and_an_empty_pool_gives_a_new_one() {
        let pool = BufferPool::with(1, 152);
        let mut a = pool.take();
        assert!(a.capacity() >= 152);
        assert!(pool.is_empty());
        a.extend_from_slice(&[7u8; 152]);
        let at = a.as_ptr();
        pool.give(a);
        assert_eq!(pool.len(), 1);
        let b = pool.take();
        assert_eq!(b.as_ptr(), at, "the same allocation comes back");
        let c = pool.take();
        assert_eq!(c.capacity(), 0, "none left: a new, empty one");
    }
}
